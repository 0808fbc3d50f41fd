# Fold a new city into the fallback model M_G (the CL rApp's job):
#   python -m uav_tl.continual new_city=york                 # quick preset
#   python -m uav_tl.continual new_city=york cl=paper cl.weighting=equal
defaults:
  - continual_schema
  - cl: quick
  - _self_

new_city: york
seed: 0
library_path: null

hydra:
  job:
    chdir: false
  run:
    dir: outputs/continual/${new_city}/${cl.weighting}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
