# Relative observations plus a 5 x 5 patch of psi around the UAV, shaped reward.
defaults:
  - relative_shaped
  - _self_
obs_mode: patch
patch_size: 5
