# @package _global_
# Transfer without selection: a library model of another city, the most recent one
# (strategy.naive_pick=random for a seeded random one). Epsilon from 0.5, the transfer budget
# (BUDGETS in uav_tl/training/config.py, TrainConfig's default).
strategy:
  name: naive
