# uav-tl: one training run. Pick a strategy on the command line:
#   python -m uav_tl.train +strategy=scratch city=synthetic_a
defaults:
  - uav_tl_schema
  - city: synthetic_a
  - radio: auto
  - env: task
  - agent: ddqn
  - logger: csv
  - finetune: guarded
  - _self_

seed: 0
num_threads: 1
device: cpu
resume: false

train:
  num_envs: 64
  frames_per_env: 16
  frames_per_update: 16
  max_episodes: 5000
  max_wall_s: 0
  stop_on_convergence: true
  checkpoint_every_s: 60
  progress: true

eval:
  every_episodes: 50
  n_pairs: 256
  seed: 12345
  success_threshold: 0.95
  gain_threshold: 0.5
  window_episodes: 150

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${city.name}/${strategy.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${city.name}-${strategy.name}-seed${seed}
