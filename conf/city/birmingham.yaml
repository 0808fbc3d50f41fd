# Statistical twin of the paper's Birmingham (docs/method.md §7.1): 0.77 km2, 59% coverage, mean 22.6 m, max 91 m,
# 4 stations, UAV 100 m.
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: birmingham
source: builtin
area_seed: 7219  # launch and target areas drawn from this seed (cities.seeded_areas)
