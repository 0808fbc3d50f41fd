# The protocol on real geometry (Sionna RT's scenes): a library of munich, etoile and
# san_francisco, M_G in real_average, florence held out; the quick preset's budgets and
# sources, 3 seeds (about 20 minutes on 2 CPU cores), plus the generalist: one map-aware policy
# over the three library scenes (minutes more), fine-tuned on florence over the seeds.
defaults:
  - /cl@cl: quick  # the one quick continual-learning setting (conf/cl/quick.yaml)
  - _self_
name: real
library_seeds: [0]
generalist_wall_s: 0
sources: decided
run_overrides: []
cl_seed: 0
experiments:
  real:
    title: "Real geometry (Sionna RT scenes; florence held out)"
    library: [munich, etoile, san_francisco]
    mg_city: real_average
    new_cities: [florence]
    seeds: [0, 1, 2]
    continual: false
    generalist: true
