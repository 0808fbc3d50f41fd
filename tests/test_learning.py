"""The DDQN learns the oracle task: a scratch run with its defaults on the paper-sized map meets the
criterion (success >= 95 % and G >= 0.5 over a 150-episode window), which no map-blind policy does.
(The twin task's learner, the training runs' default: tests/test_mapping.py.)"""

import pytest

from uav_tl.agent import AgentConfig
from uav_tl.env import WorldConfig
from uav_tl.training import Experiment
from uav_tl.transfer import ExperimentConfig


@pytest.mark.slow
def test_scratch_training_converges(tmp_path):
    # synthetic_a: 960 m x 630 m; env=oracle agent=ddqn with their defaults
    cfg = ExperimentConfig(seed=0, env=WorldConfig(), agent=AgentConfig())
    cfg.train.max_episodes = 20000
    cfg.train.progress = False
    cfg.eval.n_pairs = 128
    cfg.library.register, cfg.library.history = "none", False
    results = Experiment(cfg, tmp_path).run()
    curve = [(p["episodes"], round(p["success_rate"], 3), round(p["gain_share"], 3)) for p in results["curve"]]
    assert results["converged"], curve
    final = results["final"]
    assert final["success_rate"] >= 0.95 and final["gain_share"] >= 0.5
    assert results["curve"][0]["gain_share"] < 0.2, curve  # it had to learn
    assert results["map_gap"] > 1.15
