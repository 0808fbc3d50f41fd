# uav-tl: one training run. Pick a strategy on the command line:
#   python -m uav_tl.train +strategy=scratch city=synthetic_a
defaults:
  - uav_tl_schema
  - city: synthetic_a
  - radio: auto
  - env: twin  # the twin task (docs/twin.md); env=oracle shows the policy the true map
  - agent: mapping  # the twin task's per-city learner; agent=ddqn the TorchRL double DQN
  - logger: csv
  - finetune: guarded
  - _self_

# seed, threads, device, the training budget (train.*) and the evaluation (eval.*): their
# defaults are declared once in uav_tl.training.RunConfig and uav_tl.training.EvalConfig
# (uav_tl/training/config.py); `python -m uav_tl.train +strategy=scratch --cfg job` prints them all.

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${city.name}/${strategy.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${city.name}-${strategy.name}-seed${seed}
