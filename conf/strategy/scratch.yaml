# @package _global_
# DDQN from scratch: random weights, epsilon from 1.0. Budget 20 000 episodes: the paper's 5 000
# is too short on the new task (London's scratch runs need 9 800-15 300; benchmarks/converge.py).
strategy:
  name: scratch
agent:
  eps_init: 1.0
train:
  max_episodes: 20000
