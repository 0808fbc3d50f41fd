# wandb stays offline unless you are logged in (wandb login); `wandb sync` uploads offline runs.
backends: [csv, wandb]
group: ${city.name}-${strategy.name}
