# wandb stays offline unless you are logged in (wandb login); `wandb sync` uploads offline runs.
backends: [csv, wandb]
project: uav-tl
group: ${city.name}-${strategy.name}
tags: []
wandb_mode: auto
