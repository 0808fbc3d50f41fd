"""Checkpoints: written atomically, checked on load, never silently mismatched, and loaded with
``torch.load(weights_only=True)``: tensors, numbers, strings and containers only, so a crafted
file cannot run code (a checkpoint is a file people share)."""

from __future__ import annotations

import os
import pickle
import re
from pathlib import Path

import torch

from uav_tl.atomic import atomic_write

CHECKPOINT_VERSION = 2  # 2: no pickled objects (1 held numpy arrays and compiled segment trees)


class CheckpointError(RuntimeError):
    """A checkpoint cannot be used: corrupt, from another version, or for another network."""


def save_checkpoint(state: dict, path: str | os.PathLike) -> Path:
    path = Path(path)
    with atomic_write(path) as fh:
        torch.save({"checkpoint_version": CHECKPOINT_VERSION, **state}, fh)
    return path


def load_checkpoint(path: str | os.PathLike, expect_network: dict | None = None) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:  # weights_only refused a global: never run it
        found = re.search(r"GLOBAL ([\w.]+)", str(err))
        what = f"the Python object {found.group(1)}" if found else "a Python object"
        raise CheckpointError(f"checkpoint {path} holds {what}, which a checkpoint may not (only tensors, numbers "
                              f"and strings are read; an older uav-tl checkpoint or a crafted file)") from None
    except Exception as err:
        raise CheckpointError(f"checkpoint {path} is corrupt or unreadable ({type(err).__name__}: "
                              f"{str(err).splitlines()[0][:200] if str(err) else ''})") from None
    if not isinstance(state, dict) or state.get("checkpoint_version") != CHECKPOINT_VERSION:
        version = state.get("checkpoint_version") if isinstance(state, dict) else None
        raise CheckpointError(f"checkpoint {path} has version {version}, this library reads {CHECKPOINT_VERSION}")
    if expect_network is not None:
        found = state.get("agent", {}).get("network")
        if found != expect_network:
            raise CheckpointError(
                f"checkpoint {path} holds a network {_describe(found)}, this run builds {_describe(expect_network)}"
            )
    return state


def _describe(sig: dict | None) -> str:
    if not sig:
        return "of unknown shape"
    return f"{sig['obs_dim']} -> {sig['hidden']} -> {sig['n_actions']}"
