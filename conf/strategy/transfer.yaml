# @package _global_
# Transfer from one given library model: source=<city> (its best model) or source_id=<entry id>.
# Epsilon from 0.5, budget 6 000 episodes. The reproduction runs one per library model.
strategy:
  name: transfer
train:
  max_episodes: 6000
