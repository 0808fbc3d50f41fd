# The default task (env=task) observed through the egocentric metric crop instead of the 5 x 5 patch:
# psi and an off-map mask on 15 x 15 points 20 m apart (300 m across, one point per move) around the
# UAV, a coarse view of 15 x 15 points 80 m apart (1.2 km: mean psi, off-map share and the target's
# point), plus its offset to the target; no absolute position, so one policy can fly any map. The
# observation of a run over several cities (cities=[...]) and of the generalist (docs/generalist.md;
# docs/world.md "The coarse view": york from scratch met the criterion at 11 200 episodes with it,
# not within 20 000 without).
defaults:
  - task
  - _self_
obs_mode: crop
crop_cells: 15
crop_cell_m: 20.0
crop_coarse_m: 80.0
