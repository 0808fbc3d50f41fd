# @package _global_
# Model selection (docs/method.md §4.3): the library model of the most similar city if its similarity
# reaches tau, else the fallback model M_G. Epsilon from 0.5, budget 6 000 episodes.
strategy:
  name: selection
  tau: 0.6
  w_height: 0.2
  w_coverage: 0.2
  w_uav_altitude: 0.2
  w_map_size: 0.2
  w_stations: 0.2
  learned_weights: false
  selectable: converged  # only library models that converged in their own city ("all": any)
train:
  max_episodes: 6000
