"""Versioned ``.npz`` files: named arrays plus a JSON metadata record, written atomically.

The format behind saved radio maps, gain maps and city files: a damaged, missing or foreign
file is one error naming the file and the problem, raised as the caller's error type.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from uav_tl.atomic import atomic_write


def write_npz(path: str | os.PathLike, meta: dict, version: int, **arrays: np.ndarray) -> Path:
    path = Path(path)
    with atomic_write(path) as fh:
        np.savez_compressed(fh, meta=np.array(json.dumps({**meta, "format_version": version})), **arrays)
    return path


def read_npz(
    path: str | os.PathLike, what: str, version: int, error: type[Exception] = ValueError
) -> tuple[dict[str, np.ndarray], dict]:
    """(arrays, metadata) of a file written by :func:`write_npz` with this format ``version``."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        raw = str(arrays.pop("meta"))
    except FileNotFoundError:
        raise error(f"{what} file {path} does not exist") from None
    except Exception as err:  # zip/npz corruption surfaces as many exception types
        raise error(f"{what} file {path} is unreadable or corrupt ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as err:
        raise error(f"{what} file {path}: metadata is not valid JSON ({err})") from None
    found = meta.pop("format_version", None) if isinstance(meta, dict) else None
    if found != version:
        raise error(f"{what} file {path} has format version {found}, this library reads {version}")
    return arrays, meta
