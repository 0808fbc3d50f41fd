# The paper's scale: every library model fine-tuned on every new city, 1 000 CL rounds and 10
# seeds per strategy. Its budgets of 5 000 episodes from scratch and 2 000 for transfer are too
# short for this task (scratch needs up to 15 000, transfers up to 6 000), so runs get the quick
# preset's 20 000 and 6 000; they stop at convergence. Each experiment also trains the generalist
# (one map-aware policy over all its library cities; conf/experiment/generalist.yaml's 40 000
# episodes at most, it stops at convergence: minutes) and fine-tunes it in every new city: the
# report's "generalist" row.
# Hours on 2 CPU cores.
name: paper
library_seeds: [0]
scratch_episodes: 20000
transfer_episodes: 6000
generalist_episodes: 40000
generalist_wall_s: 0
sources: all
run_overrides: []
cl:
  rounds: 1000
  eval_every: 100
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
