# A quick preset: 60 rounds (a few minutes on 2 cores), evaluation every 20 rounds.
rounds: 60
local_episodes: 10
aggregate_every: 1
eval_every: 20
weighting: similarity
n_steps: 10
learning_starts: 1000
eps_init: 0.5
eps_decay: 0.99
num_envs: 16
frames_per_env: 16
frames_per_update: 16
checkpoint_every_rounds: 10
