# The paper as written: absolute position + target, R = -d - w_r psi - 1 + R_goal - C_out, and leaving
# the map ends the episode.
defaults:
  - task
  - _self_
obs_mode: paper
explore_starts: 0.0
reward:
  kind: paper
  w_r: 0.8
  step_penalty: 1.0
  r_goal: 2000.0
  c_out: 10000.0
  distance_unit_m: 1.0
  edge: exit
