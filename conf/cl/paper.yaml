# The paper's continual learning (docs/method.md §5): 1 000 rounds of 10 local episodes per client,
# aggregation every round, multi-step 10, replay from 1 000 transitions, evaluation every 100 rounds.
rounds: 1000
local_episodes: 10
aggregate_every: 1
eval_every: 100
weighting: similarity
n_steps: 10
learning_starts: 1000
eps_init: 0.5
eps_decay: 0.99
num_envs: 16
frames_per_env: 16
frames_per_update: 16
checkpoint_every_rounds: 10
