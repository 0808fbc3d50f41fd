# @package _global_
# Start from the library's generalist: a map-aware model (crop observation, agent=vin) trained over several
# cities at once, one that never trained in this run's city (strategy.generalist_pick=any allows one
# that did). Its zero-shot evaluation is the first point of the run; epsilon from 0.5, the transfer
# budget (BUDGETS in uav_tl/training/config.py, TrainConfig's default). Train a generalist first:
# python -m uav_tl.build_library --generalist (docs/generalist.md).
defaults:
  - override /env: crop
  - override /agent: vin  # the generalist's network (agent=cnn for a CNN generalist)
strategy:
  name: generalist
