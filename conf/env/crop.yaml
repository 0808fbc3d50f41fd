# The default task (env=task) observed through the egocentric metric crop instead of the 5 x 5 patch:
# psi and an off-map mask on 15 x 15 points 20 m apart (300 m across, one point per move) around the
# UAV, plus its offset to the target; no absolute position, so one policy can fly any map. The
# observation of a run over several cities (cities=[...]) and of the generalist (docs/generalist.md).
# env.crop_coarse_m=80 adds a coarse view (docs/world.md "The coarse view"): it sped up learning
# one city from scratch, but generalists trained with it flew unseen cities worse (README), so it
# is off here.
defaults:
  - task
  - _self_
obs_mode: crop
crop_cells: 15
crop_cell_m: 20.0
crop_coarse_m: 0.0  # no coarse view
