# The oracle task: the policy observes the true radio map around it (env.prior=truth), as every
# measurement before the twin task did (docs/task.md). Planning on what it sees then needs no
# learning (a no-detour path on the observed map meets the criterion in every task city), so this
# is a reference, not the benchmark. It is env=task's settings, under a name that says what it is.
defaults:
  - task
  - _self_
prior: truth
measurements: 0
