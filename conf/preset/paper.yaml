# The paper's scale: every library model fine-tuned on every new city, 1 000 CL rounds (cl=paper,
# CLConfig's defaults) and 10 seeds per strategy. The paper's budgets (5 000 episodes from scratch,
# 2 000 for transfer) are too short for this task, so runs get uav-tl's (BUDGETS in
# uav_tl/training/config.py, PresetConfig's defaults); they stop at convergence. Each experiment also
# trains the generalist (one map-aware policy over all its library cities, with the generalist's
# budget at most; it stops at convergence: minutes) and fine-tunes it in every new city: the
# report's "generalist" row.
# Hours on 2 CPU cores.
name: paper
library_seeds: [0]
generalist_wall_s: 0
sources: all
run_overrides: []
cl_seed: 0
experiments:
  paper:
    title: "The paper's cities (statistical twins on ray-traced maps)"
    library: [birmingham, manchester, london, rosslyn]
    mg_city: synthetic_average
    new_cities: [york, ottawa, beijing]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    continual: true
    generalist: true
  real:
    title: "Real geometry (Sionna RT scenes; florence held out)"
    library: [munich, etoile, san_francisco]
    mg_city: real_average
    new_cities: [florence]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    continual: false
    generalist: true
