# One training run of the reproduction, launched by it through Hydra's multirun (its launcher= setting):
#   python -m uav_tl.reproduce.worker -m runs_dir=<dir> run=<id>,<id>,... hydra/launcher=joblib
run: ???
runs_dir: ???

hydra:
  job:
    chdir: false
  run:
    dir: ${runs_dir}/${run}
  sweep:
    dir: ${runs_dir}
    subdir: ${run}
