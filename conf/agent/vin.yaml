# The same dueling-style double DQN with a Q-network that plans (uav_tl.agent.network.ValueIterationQNetwork):
# value iteration over the crop around the UAV (env=crop, one point per move) with a learned cost per
# point, a learned cost of the unseen rest of the route, and an MLP state value (docs/generalist.md).
defaults:
  - ddqn
  - _self_
network: vin
channels: [16, 16]  # the 1 x 1 convolutions of the cost map
hidden: [64, 64]  # the state value's MLP
plan_iterations: 30
