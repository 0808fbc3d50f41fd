# Fine-tuning that guards the transferred policy against the fine-tuning dip: the first 8 192
# frames are flown by the transferred policy itself (epsilon 0.05, no gradient updates), so the
# replay buffer starts with its own good rollouts; then the paper's recipe (epsilon from 0.5).
# Chosen over a lower epsilon, frozen layers and a smaller learning rate by
# benchmarks/transfer.py --dip-episodes 800 on the previous task
# (benchmarks/results/previous_task/transfer_york_remedies_800*.json); not re-compared on this one.
# These are the defaults of uav_tl.transfer.FineTuneConfig (uav_tl/transfer/config.py).
