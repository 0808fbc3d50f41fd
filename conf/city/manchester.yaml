# Statistical twin of the paper's Manchester (docs/method.md §7.1): 1.03 km2, 59% coverage, mean 15.8 m, max 96 m,
# 5 stations, UAV 100 m.
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: manchester
source: builtin
area_seed: 6326  # launch and target areas drawn from this seed (cities.seeded_areas)
