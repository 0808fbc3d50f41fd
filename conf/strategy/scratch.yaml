# @package _global_
# From scratch: random weights, epsilon from agent.eps_init (the DDQN's default: 1.0; agent=mapping's
# 0.05), the scratch budget (BUDGETS in uav_tl/training/config.py: the paper's 5 000 episodes are
# too short on this task).
strategy:
  name: scratch
train:
  max_episodes: ${uav_tl.budget:scratch}
