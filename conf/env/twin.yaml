# The twin task (docs/twin.md): the policy observes the operator's prior of the radio
# map (the analytic channel on the city's grid, uav_tl.radio.twin) in its 5 x 5 patch, and what the
# UAV measures of the truth (the psi of the cell it is in and of its last three cells); it flies
# through, and pays for, the true ray-traced map. Everything else is env=task's.
defaults:
  - task
  - _self_
prior: analytic
measurements: 4
