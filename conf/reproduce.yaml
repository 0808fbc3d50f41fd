# uav-tl: the paper's protocol end to end (python -m uav_tl.reproduce preset=quick).
defaults:
  - reproduce_schema
  - preset: quick
  - launcher: joblib  # or submitit_local, submitit_slurm (uav_tl/reproduce/config.py)
  - _self_

out: outputs/reproduce/${preset.name}
jobs: 2
tracker: wandb
only: null
report_only: false

hydra:
  job:
    chdir: false
  run:
    dir: ${out}/invocations/${now:%Y-%m-%d_%H-%M-%S}
