# Statistical twin of the paper's Rosslyn (docs/method.md §7.1): 0.31 km2, 69% coverage, mean 31.2 m, max 123 m,
# 3 stations, UAV 140 m.
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: rosslyn
source: builtin
area_seed: 4202  # launch and target areas drawn from this seed (cities.seeded_areas)
