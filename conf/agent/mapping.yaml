# The model-based per-city learner of the twin task (uav_tl.agent.mapping, docs/twin.md "Learners"):
# it learns the city's true map from the UAV's measurements, starting from the prior it is shown, and
# flies the cheapest route on what it has learned. Needs env.measurements >= 1 (env=twin) and one city.
# What it stores and transfers (naive, selection, mg, continual learning) is its model of where the
# prior errs (uav_tl.agent.correction). Its settings are declared in uav_tl.agent.AgentConfig (map_*, eps_*).
defaults:
  - ddqn
  - _self_
algorithm: mapping
eps_init: 0.05  # a few random moves; flying the estimate's cheapest route measures what it gets wrong
eps_decay: 1.0
eps_min: 0.05
