# Statistical twin of the paper's Ottawa (docs/method.md §7.1): 0.60 km2, 72% coverage, mean 15.3 m, max 52 m,
# 4 stations, UAV 70 m.
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: ottawa
source: builtin
area_seed: 720  # launch and target areas drawn from this seed (cities.seeded_areas)
