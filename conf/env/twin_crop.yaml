# The twin task (env=twin, docs/twin.md) observed through env=crop's egocentric crop of the prior instead
# of the 5 x 5 patch: no absolute position, so one learner can fly several cities. The observation of a
# run over several cities on the twin task (+experiment=generalist, docs/twin.md "The generalist").
defaults:
  - crop
  - _self_
prior: analytic
measurements: 4
