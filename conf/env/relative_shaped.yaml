# Relative observations with the shaped reward (the default: it learns; see README).
speed: 20.0
step_time: 1.0
max_steps: 100
obs_mode: relative
patch_size: 5
patch_stride_cells: 0
reward:
  kind: shaped
  w_r: 0.8
  gamma: ${agent.gamma}
  goal_bonus: 2.0
  exit_penalty: 30.0
  scale: 0.1
users:
  n_users: 20
  spread_m: 40.0
  drift_m: 60.0
