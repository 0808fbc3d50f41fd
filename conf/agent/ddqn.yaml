# Dueling double DQN with TorchRL's DQNLoss, multi-step returns and prioritized replay
# (docs/task.md, "The learner"). Its settings and their defaults are declared once, with what each
# means and why it has its value, in uav_tl.agent.AgentConfig (uav_tl/agent/config.py); this option
# keeps them all. `python -m uav_tl.train +strategy=scratch --cfg job` prints them. Override any,
# e.g. agent.n_steps=30 agent.lr=1e-3 (the paper's).
defaults:
  - ddqn_config  # AgentConfig's defaults (uav_tl.config.BASE_OPTIONS): the schema's own agent is the mapping learner
  - _self_
