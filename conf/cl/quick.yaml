# The one quick continual-learning setting, used by `python -m uav_tl.continual` (its default), the
# reproduction's quick and real presets (preset.cl) and `python -m uav_tl.oran deploy --quick`: 30
# rounds (minutes on 2 cores), evaluation every 10 rounds; the rest as cl=paper.
rounds: 30
eval_every: 10
