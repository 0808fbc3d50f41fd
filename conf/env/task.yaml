# The default task (docs/task.md): a 5 x 5 patch of psi around the UAV plus its offset to the target,
# the shaped reward with the outage weight that makes the map decide the path, and a geofenced edge.
speed: 20.0
step_time: 1.0
max_steps: 100
obs_mode: patch
patch_size: 5
patch_stride_cells: 0
explore_starts: 0.5  # share of training episodes launched anywhere on the map (evaluation: its own pairs)
reward:
  kind: shaped
  w_r: 5.0
  gamma: ${agent.gamma}
  goal_bonus: 2.0
  exit_penalty: 100.0  # 30 (1 + w_r) / 1.8: with edge=exit, leaving must cost more than the longest route
  edge: fence  # a move off the map is refused; exit: it ends the episode (the paper's C_out)
  scale: 0.1
users:
  n_users: 20
  spread_m: 40.0
  drift_m: 60.0
