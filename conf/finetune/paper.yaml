# The paper's recipe (docs/method.md §3): start from the transferred weights with epsilon 0.5; nothing else.
eps_init: 0.5
prefill_frames: 0
prefill_epsilon: 0.05
freeze_episodes: 0
lr_scale: 1.0
lr_scale_episodes: 0
zero_shot_eval: true
