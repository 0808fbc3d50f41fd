# A log-distance shadowing map (no building geometry) the size of the paper's (960 m x 630 m at 5 m,
# 4 stations, 100 m): the default city. Its size, cell and map seed are CityConfig's defaults.
name: synthetic_a
source: shadowing
altitude: 100
n_stations: 4
launch_area: {cx: 150, cy: 150, width: 200, height: 200}
target_area: {cx: 700, cy: 380, width: 400, height: 400}
