# @package _global_
# DDQN from scratch: random weights, epsilon from 1.0, the paper's budget of 5 000 episodes.
strategy:
  name: scratch
agent:
  eps_init: 1.0
train:
  max_episodes: 5000
