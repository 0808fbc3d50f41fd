# Fine-tuning that guards the transferred policy against the fine-tuning dip: a low starting
# epsilon, the first 8 192 frames flown by the transferred policy itself (epsilon 0.05, no
# updates) so the buffer starts with its good rollouts, and a smaller learning rate at first.
# Measured against the paper's recipe in benchmarks/transfer.py (README).
eps_init: 0.1
prefill_frames: 8192
prefill_epsilon: 0.05
freeze_episodes: 0
lr_scale: 0.3
lr_scale_episodes: 300
zero_shot_eval: true
