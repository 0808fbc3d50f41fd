# A small shadowing map (480 m x 320 m) for quick runs and CI.
name: synthetic_small
source: shadowing
width_m: 480
height_m: 320
cell_size: 5
altitude: 100
n_stations: 3
map_seed: 2
launch_area: {cx: 60, cy: 60, width: 100, height: 100}
target_area: {cx: 360, cy: 200, width: 200, height: 200}
