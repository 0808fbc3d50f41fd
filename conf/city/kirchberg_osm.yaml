# A small real OpenStreetMap extract (225 m x 225 m): osmnx's test file "munich-small.osm", whose
# buildings lie in Kirchberg an der Iller. (c) OpenStreetMap contributors, ODbL 1.0.
# Real geometry. Overrides: altitude, n_stations, station_seed.
name: kirchberg_osm
source: builtin
