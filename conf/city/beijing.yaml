# Statistical twin of the paper's Beijing (docs/method.md §7.1): 0.56 km2, 47% coverage, mean 10.4 m, max 23 m,
# 3 stations, UAV 40 m.
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: beijing
source: builtin
area_seed: 7517  # launch and target areas drawn from this seed (cities.seeded_areas)
