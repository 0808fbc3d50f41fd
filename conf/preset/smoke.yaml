# Tiny budgets, for CI: every stage, table and figure of the protocol in a few minutes, on the
# smallest plan that still has each of them (two library cities, two new cities of which the first
# is folded into M_G, two seeds). The numbers mean nothing (nothing trains long enough to converge).
# The real experiment trains the generalist too (a tiny budget; paper: off), so the generalist's
# stage, row and tables are in the smoke report as well.
name: smoke
library_seeds: [0]
scratch_episodes: 60
transfer_episodes: 60
generalist_episodes: 60
run_overrides:
  - train.num_envs=32
  - agent.learning_starts=300
  - agent.buffer_size=20000
  - agent.n_steps=5
  - eval.every_episodes=30
  - eval.n_pairs=32
  - finetune.prefill_frames=512
cl:
  rounds: 2
  local_episodes: 2
  eval_every: 1
  learning_starts: 200
  checkpoint_every_rounds: 1
cl_seed: 0
experiments:
  paper:
    title: "The paper's cities (statistical twins on ray-traced maps)"
    library: [london, rosslyn]
    mg_city: synthetic_average
    new_cities: [york, ottawa]
    seeds: [0, 1]
    continual: true
  real:
    title: "Real geometry (Sionna RT scenes; florence held out)"
    library: [munich, etoile]
    mg_city: real_average
    new_cities: [florence]
    seeds: [0, 1]
    continual: false
    generalist: true
