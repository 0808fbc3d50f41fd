# Dueling double DQN with TorchRL's DQNLoss and prioritized replay (README, "The learner").
hidden: [128, 128]
lr: 3.0e-4  # the paper: 1e-3 (docs/task.md, "The learner")
gamma: 0.995  # with 0.99 the reward's exact optimum hovers instead of crossing outage (docs/task.md)
n_steps: 10  # the paper uses 30; 5 learns how bad hovering is too slowly here (benchmarks/converge.py)
buffer_size: 100000
learning_starts: 5000
batch_size: 128  # the paper: 32 (docs/task.md, "The learner")
alpha: 0.6
beta: 0.4
loss: l2
grad_clip: 10.0
target_update: soft
tau: 0.01
hard_update_episodes: 5
eps_init: 1.0
eps_decay: 0.998
eps_min: 0.05
updates_per_sample: 8  # gradient steps per prioritized sample (1 = textbook PER); README
policy_average: 0.003  # the evaluated, stored and served policy: a running average of the online network
