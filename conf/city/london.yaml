# Statistical twin of the paper's London (SPEC §7): 1.29 km2, 71% coverage, mean 23.8 m, max 293 m, 10 stations, UAV 200 m.
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: london
source: builtin
