# Sionna RT's real San Francisco scene (with terrain; heights above ground), 5 stations.
# Real geometry. Overrides: altitude, n_stations, station_seed.
name: san_francisco
source: builtin
