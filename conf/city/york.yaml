# Statistical twin of the paper's York (docs/method.md §7.1): 0.63 km2, 49% coverage, mean 9.8 m, max 22 m,
# 8 stations, UAV 50 m.
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: york
source: builtin
area_seed: 2499  # launch and target areas drawn from this seed (cities.seeded_areas)
