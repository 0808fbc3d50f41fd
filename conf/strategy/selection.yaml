# @package _global_
# Model selection (docs/method.md §4.3): the library model of the most similar city if its similarity
# reaches tau, else the fallback model M_G. Epsilon from 0.5, the transfer budget (BUDGETS in
# uav_tl/training/config.py, TrainConfig's default). tau (0.6), the five similarity weights (0.2
# each), strategy.selectable (converged models only) and strategy.learned_weights are
# StrategyConfig's defaults (uav_tl/transfer/config.py).
strategy:
  name: selection
