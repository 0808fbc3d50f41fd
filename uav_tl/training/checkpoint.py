"""Checkpoints: written atomically, checked on load, never silently mismatched, and loaded with
``torch.load(weights_only=True)``: tensors, numbers, strings and containers only, so a crafted
file cannot run code (a checkpoint is a file people share)."""

from __future__ import annotations

import io
import os
import pickle
import re
from pathlib import Path

import torch

from uav_tl.agent.network import describe_signature
from uav_tl.atomic import write_bytes

CHECKPOINT_VERSION = 3  # 3: the world's and the collector's state (exact resume); 2: no pickled objects


class CheckpointError(RuntimeError):
    """A checkpoint cannot be used: corrupt, from another version, or for another network."""


# what a checkpoint holds (Experiment.save), checked before a run that resumes it builds anything:
# key -> the types its value may have
LAYOUT = {
    "agent": (dict,),
    "counters": (dict,),
    "curve": (list,),
    "convergence": (dict,),
    "rng": (dict,),
    "world": (dict,),
    "carrier": (dict, type(None)),
    "config": (dict,),
}
COUNTERS = {"frames": (int,), "episodes": (int,), "updates": (int,), "evaluations": (int,), "wall_s": (int, float)}
RNG = {"torch": (torch.Tensor,), "numpy": (list, tuple), "python": (list, tuple)}


def layout_errors(state: dict, layout: dict | None = None) -> list[str]:
    """What a checkpoint's ``state`` lacks or holds with the wrong type, as ``"rng is missing"``;
    ``layout``: key -> the types its value may have (None: a training run's, :data:`LAYOUT`, with
    its counters and rng checked too)."""
    if layout is not None:
        return _part_errors(state, layout)
    errors = _part_errors(state, LAYOUT)
    if errors:
        return errors
    return _part_errors(state["counters"], COUNTERS, "counters.") + _part_errors(state["rng"], RNG, "rng.")


def _part_errors(part: dict, layout: dict, prefix: str = "") -> list[str]:
    errors = []
    for key, types in layout.items():
        if key not in part:
            errors.append(f"{prefix}{key} is missing")
            continue
        value = part[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
            expected = " or ".join("None" if t is type(None) else t.__name__ for t in types)
            errors.append(f"{prefix}{key} is a {type(value).__name__} ({shown}), expected {expected}")
    return errors


def save_checkpoint(state: dict, path: str | os.PathLike) -> Path:
    """Write ``state`` atomically: the previous checkpoint stays whole until the new one is (a full
    disk is a :class:`~uav_tl.atomic.StorageError` naming the space needed)."""
    path = Path(path)
    buf = io.BytesIO()
    torch.save({"checkpoint_version": CHECKPOINT_VERSION, **state}, buf)
    write_bytes(path, buf.getvalue())
    return path


def load_checkpoint(path: str | os.PathLike, expect_network: dict | None = None, layout: dict | None = None) -> dict:
    """The checkpoint at ``path``, read without unpickling objects; a :class:`CheckpointError` (one
    line) if it is not one, lacks a part of ``layout`` (None: a training run's) or holds another
    network than ``expect_network``."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        found = re.search(r"GLOBAL ([\w.]+)", str(err))
        if not found:  # not a refused object but bytes that are no pickle at all
            raise CheckpointError(f"checkpoint {path} is corrupt or unreadable (not a checkpoint's data)") from None
        # weights_only refused a global: it is named, never run
        raise CheckpointError(
            f"checkpoint {path} holds the Python object {found.group(1)}, which a checkpoint may "
            f"not (only tensors, numbers and strings are read; an older uav-tl checkpoint or a "
            f"crafted file)"
        ) from None
    except Exception as err:
        raise CheckpointError(
            f"checkpoint {path} is corrupt or unreadable ({type(err).__name__}: "
            f"{str(err).splitlines()[0][:200] if str(err) else ''})"
        ) from None
    if not isinstance(state, dict) or state.get("checkpoint_version") != CHECKPOINT_VERSION:
        version = state.get("checkpoint_version") if isinstance(state, dict) else None
        raise CheckpointError(f"checkpoint {path} has version {version}, this library reads {CHECKPOINT_VERSION}")
    errors = layout_errors(state, layout)
    if errors:
        raise CheckpointError(f"checkpoint {path} cannot be resumed: {'; '.join(errors)}")
    if expect_network is not None:
        found = state.get("agent", {}).get("network")
        if found != expect_network:
            raise CheckpointError(
                f"checkpoint {path} holds a network {describe_signature(found)}, "
                f"this run builds {describe_signature(expect_network)}"
            )
    return state
