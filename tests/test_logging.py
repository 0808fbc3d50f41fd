import csv
import time

import pytest
from conftest import small_config

from uav_tl.training import Experiment


def read_csv(path):
    with open(path) as fh:
        return [(int(float(step)), float(value)) for step, value in csv.reader(fh)]


@pytest.mark.slow
def test_csv_logger_writes_curves(tmp_path):
    Experiment(small_config(), tmp_path).run()
    scalars = next((tmp_path / "logs").glob("*/scalars"))
    success = read_csv(scalars / "eval" / "success_rate.csv")
    assert len(success) >= 3 and all(0.0 <= v <= 1.0 for _, v in success)
    eps = read_csv(scalars / "epsilon.csv")
    assert eps[0][1] <= 1.0 and eps[-1][1] < eps[0][1]  # the schedule decays
    assert read_csv(scalars / "loss.csv")


@pytest.mark.slow
def test_tensorboard_and_wandb_offline(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc: not logged in, so offline
    cfg = small_config()
    cfg.logger.backends = ["csv", "tensorboard", "wandb"]
    cfg.logger.group, cfg.logger.tags = "tests", ["ci"]
    Experiment(cfg, tmp_path).run()
    assert list((tmp_path / "logs").rglob("events.out.tfevents.*"))
    deadline = time.time() + 60
    while time.time() < deadline:  # wandb's writer may flush after finish() returns
        files = list((tmp_path / "wandb").glob("offline-run-*/run-*.wandb"))
        if files and files[0].stat().st_size > 0:
            break
        time.sleep(0.5)
    assert files and files[0].stat().st_size > 0
