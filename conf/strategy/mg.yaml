# @package _global_
# Always the fallback model M_G (the newest version in the library). Epsilon from 0.5, the transfer
# budget (BUDGETS in uav_tl/training/config.py, TrainConfig's default).
strategy:
  name: mg
