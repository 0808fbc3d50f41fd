# @package _global_
# Start from the library's generalist: a model trained over several cities at once, one that never
# trained in this run's city (strategy.generalist_pick=any allows one that did). Its zero-shot
# evaluation is the first point of the run; the transfer budget (BUDGETS in uav_tl/training/config.py,
# TrainConfig's default). On the twin task (the default) it is the mapping learner's model of where the
# prior errs, trained by +experiment=generalist; the oracle task's generalist (+experiment=generalist_oracle)
# is fine-tuned with its own observation and network: +strategy=generalist env=crop agent=vin. Train a
# generalist first: python -m uav_tl.build_library --generalist (docs/generalist.md, docs/twin.md).
strategy:
  name: generalist
