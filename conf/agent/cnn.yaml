# The same dueling double DQN with a convolutional Q-network: 3 x 3 convolutions over the map patch
# around the UAV (needs env.obs_mode=patch, the default task), then fully connected layers.
defaults:
  - ddqn
  - _self_
network: cnn
channels: [16, 32]
hidden: [128]
