# Statistical twin of the paper's London (docs/method.md §7.1): 1.29 km2, 71% coverage, mean 23.8 m, max 293 m,
# 10 stations, UAV 200 m in the paper; this twin flies at 70 m (higher, its map is outage nearly everywhere:
# docs/task.md).
# Twins are statistical twins, not the real geometry. Overrides: altitude, n_stations, station_seed, layout_seed.
name: london
source: builtin
area_seed: 6181  # launch and target areas drawn from this seed (cities.seeded_areas)
