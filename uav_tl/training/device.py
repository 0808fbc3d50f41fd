"""The ``device`` setting checked against this machine before anything is built: a device type
torch does not know (``device=tpu``) or a device the machine lacks (``device=cuda:7`` with two GPUs,
``device=cuda`` with none) is refused in one line that names it and the devices there are, instead
of a traceback from torch once the world is built."""

from __future__ import annotations

from typing import Optional

import torch

from uav_tl.ranges import ConfigRangeError

ACCELERATORS = ("cuda", "xpu", "mps")  # device types whose torch.<type> module counts the devices


def available_devices() -> list[str]:
    """The devices a run may name here: ``cpu`` and each accelerator by its index."""
    out = ["cpu"]
    for kind in ACCELERATORS:
        module = getattr(torch, kind, None)
        if module is not None and module.is_available():
            out += [f"{kind}:{i}" for i in range(module.device_count())]
    return out


def device_error(device: str) -> Optional[str]:
    """Why ``device`` cannot run here (one line naming what is available), or None."""
    available = available_devices()
    here = f"(available: {', '.join(available)})"
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError, TypeError):
        return f"device={device!r} is not a device torch knows {here}"
    if dev.type == "cpu" or str(dev) in available:
        return None
    if dev.index is None and any(a.startswith(f"{dev.type}:") for a in available):
        return None  # cuda: the current one of those there are
    return f"device={device!r} is not on this machine {here}"


def check_device(device: str) -> None:
    """Raise :class:`~uav_tl.ranges.ConfigRangeError` (one line) if ``device`` cannot run here."""
    why = device_error(device)
    if why:
        raise ConfigRangeError(why)
