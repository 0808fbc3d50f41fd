# @package _global_
# Always the fallback model M_G (the newest version in the library). Epsilon from 0.5, budget 2 000 episodes.
strategy:
  name: mg
train:
  max_episodes: 2000
