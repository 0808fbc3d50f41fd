"""Loggers through TorchRL's classes: CSV (default), TensorBoard and wandb (offline by default).

:data:`LOGGERS` maps a ``logger.backends`` name to a factory
``(cfg: LoggerConfig, log_dir: Path, exp_name: str, config: dict) -> torchrl Logger``; a run logs
every scalar to each backend it lists. CSV and TensorBoard come from TorchRL's ``get_logger``.
"""

from __future__ import annotations

import netrc
import os
from pathlib import Path
from typing import Optional

from torchrl.record.loggers import Logger, WandbLogger, get_logger

from uav_tl.ranges import check_ranges
from uav_tl.training.config import LOGGERS, LoggerConfig


def wandb_logged_in() -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:
        rc = netrc.netrc(os.path.expanduser("~/.netrc"))
        return any(host and "wandb" in host for host in rc.hosts)
    except (FileNotFoundError, netrc.NetrcParseError, OSError):
        return False


def csv_logger(cfg: LoggerConfig, log_dir: Path, exp_name: str, config: Optional[dict]) -> Logger:
    return get_logger("csv", logger_name=str(log_dir), experiment_name=exp_name)


def tensorboard_logger(cfg: LoggerConfig, log_dir: Path, exp_name: str, config: Optional[dict]) -> Logger:
    return get_logger("tensorboard", logger_name=str(log_dir), experiment_name=exp_name)


def wandb_logger(cfg: LoggerConfig, log_dir: Path, exp_name: str, config: Optional[dict]) -> Logger:
    """Offline unless ``wandb_mode=online`` (or ``auto`` and logged in); its files go to the run folder."""
    mode = cfg.wandb_mode
    if mode == "auto":
        mode = "online" if wandb_logged_in() else "offline"
    previous = os.environ.get("WANDB_MODE")
    logger = WandbLogger(
        exp_name,
        offline=(mode == "offline"),
        save_dir=str(log_dir.parent),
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
    return logger


class MultiLogger:
    """Fans scalars out to every configured logger backend (:data:`LOGGERS`)."""

    def __init__(self, cfg: LoggerConfig, run_dir: Path, exp_name: str, config: dict | None = None):
        check_ranges(cfg, "logger.")
        log_dir = Path(run_dir) / "logs"
        self.loggers: list[Logger] = [LOGGERS.get(b)(cfg, log_dir, exp_name, config) for b in cfg.backends]

    def log(self, scalars: dict, step: int) -> None:
        for logger in self.loggers:
            for name, value in scalars.items():
                if value is not None:
                    logger.log_scalar(name, float(value), step=step)

    def close(self) -> None:
        for logger in self.loggers:
            if isinstance(logger, WandbLogger):
                logger.experiment.finish()
