# A second shadowing map: other station layout and shadowing, 6 stations, 80 m altitude.
name: synthetic_b
source: shadowing
width_m: 960
height_m: 630
cell_size: 5
altitude: 80
n_stations: 6
map_seed: 1
launch_area: {cx: 810, cy: 480, width: 200, height: 200}
target_area: {cx: 260, cy: 250, width: 400, height: 400}
