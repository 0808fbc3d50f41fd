# @package _global_
# Transfer from one given library model: source=<city> (its best model) or source_id=<entry id>.
# Epsilon from 0.5, budget 2 000 episodes (SPEC §3). The reproduction runs one per library model.
strategy:
  name: transfer
train:
  max_episodes: 2000
