# @package _global_
# Always the fallback model M_G (the newest version in the library). Epsilon from 0.5, budget 6 000 episodes.
strategy:
  name: mg
train:
  max_episodes: 6000
