# @package _global_
# From scratch: random weights, epsilon from agent.eps_init (the DDQN's default: 1.0; agent=mapping's 0.05). Budget 20 000 episodes: the paper's 5 000
# is too short on the new task (London's scratch runs need 9 800-15 300; benchmarks/converge.py).
strategy:
  name: scratch
train:
  max_episodes: 20000
