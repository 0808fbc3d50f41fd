# @package _global_
# Transfer from one given library model: source=<city> (its best model) or source_id=<entry id>.
# Epsilon from 0.5, the transfer budget (BUDGETS in uav_tl/training/config.py, TrainConfig's
# default). The reproduction runs one per library model.
strategy:
  name: transfer
