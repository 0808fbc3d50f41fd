# The default task (docs/task.md): a 5 x 5 patch of psi around the UAV plus its offset to the target,
# the shaped reward with the outage weight that makes the map decide the path, and a geofenced edge.
# Every setting and its default is declared once in uav_tl.env.WorldConfig, with the reward's in
# uav_tl.env.RewardParams (both in uav_tl/env/config.py); this option keeps them and ties the reward's
# discount to the learner's.
reward:
  gamma: ${agent.gamma}
