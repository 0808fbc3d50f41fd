# The task with the position-only observation (offsets to the target and to the map's edges, no radio
# information): a policy can only remember one map (benchmarks/converge.py, variant "relative").
defaults:
  - task
  - _self_
obs_mode: relative
