"""Config dataclasses from the nested dicts that ``dataclasses.asdict`` writes (a run's
``config.json``, a checkpoint's config, a library entry's training config)."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any


def dataclass_from(cls, data: Any):
    """A ``cls`` instance from a (possibly nested) dict; keys the dataclass does not have are
    ignored, missing ones keep their defaults. Anything but a dict is returned as it is."""
    if not dataclasses.is_dataclass(cls) or not isinstance(data, dict):
        return data
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data or not f.init:
            continue
        value, hint = data[f.name], hints.get(f.name)
        for candidate in (hint, *typing.get_args(hint)):
            if dataclasses.is_dataclass(candidate) and isinstance(value, dict):
                value = dataclass_from(candidate, value)
                break
        kwargs[f.name] = value
    return cls(**kwargs)
