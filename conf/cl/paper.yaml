# The paper's continual learning (docs/method.md §5): 1 000 rounds of 10 local episodes per client,
# aggregation every round, multi-step 10, replay from 1 000 transitions, evaluation every 100 rounds.
# These are the defaults of uav_tl.continual.CLConfig (uav_tl/continual/config.py), declared there once.
