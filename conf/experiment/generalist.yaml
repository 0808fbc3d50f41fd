# @package _global_
# Train a generalist of the twin task (docs/twin.md, "The generalist"): one mapping learner over several
# cities in one batched world (env=twin_crop: no absolute position), each UAV's city drawn per episode,
# evaluated in every city; converged when the criterion holds in all of them. It keeps a measured map
# per city and ONE model of where the prior errs (uav_tl.agent.correction), refitted on every city's
# measured cells: that model is what it is, registered in the library as kind "generalist", flown
# zero-shot and fine-tuned in a city it never flew (+strategy=generalist).
#   python -m uav_tl.train +strategy=scratch +experiment=generalist                  # the paper's library
#   python -m uav_tl.train +strategy=scratch +experiment=generalist 'cities=[munich,etoile,san_francisco]'
# The oracle task's generalist (the planning Q-network on the true map's crop) is +experiment=generalist_oracle.
defaults:
  - override /env: twin_crop
  - override /agent: mapping
cities: [birmingham, manchester, london, rosslyn]
library:
  register: generalist
train:
  max_episodes: ${uav_tl.budget:generalist}  # BUDGETS in uav_tl/training/config.py
  progress_every_s: 30
hydra:
  run:
    dir: outputs/generalist/${strategy.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    subdir: generalist-${strategy.name}-seed${seed}
