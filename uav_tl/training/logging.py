"""Loggers through TorchRL's classes: CSV (default), TensorBoard and wandb (offline by default)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger, WandbLogger

from uav_tl.ranges import bounded, check_ranges

BACKENDS = ("csv", "tensorboard", "wandb")


@dataclass
class LoggerConfig:
    backends: List[str] = bounded(factory=lambda: ["csv"], choices=BACKENDS)
    project: str = "uav-tl"
    group: Optional[str] = None
    tags: List[str] = field(default_factory=list)
    wandb_mode: str = bounded(
        "auto", choices=("auto", "offline", "online")
    )  # auto: online when logged in to wandb, else offline | offline | online


def wandb_logged_in() -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:
        import netrc

        rc = netrc.netrc(os.path.expanduser("~/.netrc"))
        return any(host and "wandb" in host for host in rc.hosts)
    except (FileNotFoundError, netrc.NetrcParseError, OSError):
        return False


class MultiLogger:
    """Fans scalars out to every configured TorchRL logger."""

    def __init__(self, cfg: LoggerConfig, run_dir: Path, exp_name: str, config: dict | None = None):
        check_ranges(cfg, "logger.")
        self.loggers: list[Logger] = []
        log_dir = str(run_dir / "logs")
        for backend in cfg.backends:
            if backend == "csv":
                self.loggers.append(CSVLogger(exp_name, log_dir=log_dir))
            elif backend == "tensorboard":
                self.loggers.append(TensorboardLogger(exp_name, log_dir=log_dir))
            elif backend == "wandb":
                mode = cfg.wandb_mode
                if mode == "auto":
                    mode = "online" if wandb_logged_in() else "offline"
                previous = os.environ.get("WANDB_MODE")
                logger = WandbLogger(
                    exp_name,
                    offline=(mode == "offline"),
                    save_dir=str(run_dir),
                    project=cfg.project,
                    group=cfg.group,
                    tags=list(cfg.tags),
                    config=config,
                )
                # TorchRL's WandbLogger sets WANDB_MODE for the whole process and never restores it
                if previous is None:
                    os.environ.pop("WANDB_MODE", None)
                else:
                    os.environ["WANDB_MODE"] = previous
                self.loggers.append(logger)

    def log(self, scalars: dict, step: int) -> None:
        for logger in self.loggers:
            for name, value in scalars.items():
                if value is not None:
                    logger.log_scalar(name, float(value), step=step)

    def close(self) -> None:
        for logger in self.loggers:
            if isinstance(logger, WandbLogger):
                logger.experiment.finish()
