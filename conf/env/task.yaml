# The task of docs/task.md, on the true map (what env=oracle names): a 5 x 5 patch of psi around the UAV
# plus its offset to the target, the shaped reward with the outage weight that makes the map decide the
# path, and a geofenced edge. The twin task (env=twin, the default) is this world shown a prior instead.
# Every setting and its default is declared once in uav_tl.env.WorldConfig, with the reward's in
# uav_tl.env.RewardParams (both in uav_tl/env/config.py); this option keeps them and ties the reward's
# discount to the learner's.
defaults:
  - world_config  # WorldConfig's defaults (uav_tl.config.BASE_OPTIONS): the schema's own world is the twin task
  - _self_
reward:
  gamma: ${agent.gamma}
