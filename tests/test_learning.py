"""The DDQN learns: a scratch run with the library defaults on the paper-sized map reaches the criterion."""

from uav_tl.training import Experiment, ExperimentConfig


def test_scratch_training_converges(tmp_path):
    cfg = ExperimentConfig(seed=0)  # synthetic_a: 960 m x 630 m, relative observations, shaped reward, n = 5
    cfg.train.max_episodes = 6000
    cfg.train.progress = False
    cfg.eval.n_pairs = 128
    results = Experiment(cfg, tmp_path).run()
    curve = [(p["episodes"], round(p["success_rate"], 3)) for p in results["curve"]]
    assert results["converged"], curve
    final = results["final"]
    assert final["success_rate"] >= 0.9 and final["regret_ratio"] <= 1.10
    assert results["curve"][0]["success_rate"] < 0.5, curve  # it had to learn
