# @package _global_
# The generalist of the oracle task (docs/generalist.md): one map-aware policy (the crop of the TRUE map
# and the planning Q-network, agent=vin) over several cities in one batched world, each UAV's city drawn
# per episode, evaluated in every city; converged when the criterion holds in all of them. Registered in
# the library as kind "generalist". agent=cnn trains the convolutional network instead (it did not
# converge: docs/generalist.md). The twin task's generalist is +experiment=generalist.
#   python -m uav_tl.train +strategy=scratch +experiment=generalist_oracle                  # the paper's library
#   python -m uav_tl.train +strategy=scratch +experiment=generalist_oracle 'cities=[munich,etoile,san_francisco]'
defaults:
  - override /env: crop
  - override /agent: vin
cities: [birmingham, manchester, london, rosslyn]
library:
  register: generalist
agent:
  eps_init: 1.0
  eps_decay: 0.9995  # per finished episode: several cities take more episodes than one
train:
  max_episodes: ${uav_tl.budget:generalist}  # BUDGETS in uav_tl/training/config.py
  progress_every_s: 30
eval:
  every_episodes: 500
  window_episodes: 1000
  n_pairs: 128
hydra:
  run:
    dir: outputs/generalist_oracle/${strategy.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    subdir: generalist_oracle-${strategy.name}-seed${seed}
