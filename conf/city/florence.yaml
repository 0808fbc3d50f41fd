# Sionna RT's real Florence scene, measured by ray casting, 5 stations.
# Real geometry. Overrides: altitude, n_stations, station_seed.
name: florence
source: builtin
