# @package _global_
# A run of well under a minute on 2 cores: small map, small budget. CI runs it.
defaults:
  - override /city: synthetic_small
train:
  num_envs: 32
  max_episodes: 300
  stop_on_convergence: false
  progress: false
agent:
  learning_starts: 500
  buffer_size: 20000
  n_steps: 5
eval:
  every_episodes: 100
  n_pairs: 64
