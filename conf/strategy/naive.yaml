# @package _global_
# Transfer without selection: a library model of another city, the most recent one
# (strategy.naive_pick=random for a seeded random one). Epsilon from 0.5, budget 6 000 episodes.
strategy:
  name: naive
train:
  max_episodes: 6000
