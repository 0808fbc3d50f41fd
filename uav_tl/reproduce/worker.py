"""One training run of the reproduction, as a Hydra task (the protocol launches a multirun of these
through Hydra's launcher: joblib, submitit_local or submitit_slurm). ``<runs_dir>/<run>/run.json``
holds the run's resolved training config; the run writes ``results.json`` (done) or ``error.json``
(failed) beside it, and ``timing.json`` (wall and CPU seconds)."""

from __future__ import annotations

import json
import os
import time
import traceback
from pathlib import Path

import hydra
from omegaconf import DictConfig

from uav_tl import CONF_DIR
from uav_tl.atomic import write_text
from uav_tl.registry import load_plugins


def run_one(run_dir: Path) -> None:
    from omegaconf import OmegaConf

    from uav_tl.transfer import ExperimentConfig
    from uav_tl.transfer.strategies import run_experiment

    spec = json.loads((run_dir / "run.json").read_text())
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(ExperimentConfig), spec["config"]))
    cfg.resume = True  # a run killed midway continues from its checkpoint
    (run_dir / "error.json").unlink(missing_ok=True)
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        run_experiment(cfg, run_dir)
    except Exception as err:  # noqa: BLE001 - recorded, and the protocol reports it; other runs go on
        write_text(
            run_dir / "error.json",
            json.dumps({"error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()}, indent=1),
        )
        print(f"[uav-tl reproduce] {run_dir.name} failed: {type(err).__name__}: {err}", flush=True)
        return
    write_text(
        run_dir / "timing.json",
        json.dumps({"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu, "pid": os.getpid()}),
    )


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="reproduce_worker")
def main(cfg: DictConfig) -> None:
    run_one(Path(cfg.runs_dir) / cfg.run)


if __name__ == "__main__":
    load_plugins()  # the extensions the parent command loaded (it stopped if one was broken)
    main()
