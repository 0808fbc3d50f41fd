# @package _global_
# DDQN from scratch: random weights, epsilon from 1.0, the scratch budget (BUDGETS in
# uav_tl/training/config.py: the paper's 5 000 episodes are too short on this task).
strategy:
  name: scratch
agent:
  eps_init: 1.0
train:
  max_episodes: ${uav_tl.budget:scratch}
