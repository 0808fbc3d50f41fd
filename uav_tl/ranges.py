"""Allowed values of config settings, declared beside each field and checked in one place.

A config dataclass declares a setting's range with :func:`bounded`::

    gamma: float = bounded(0.995, gt=0, le=1)
    loss: str = bounded("l2", choices=("l2", "smooth_l1", "l1"))

and :func:`check_ranges` walks a whole config (nested dataclasses, lists) before anything is
built, so ``agent.gamma=2`` stops with one line naming the key, the value and the range instead
of a loss that diverges later. Every float must be finite. A dataclass may add rules that tie
several fields together in a ``range_errors(self) -> list[str]`` method (messages with keys
relative to it), checked once its fields are in range. The command line, the Python API and the
O-RAN job overrides all use this, and the O-RAN API publishes the same ranges in its JSON schema
(:meth:`Range.json_schema`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any, Optional, Sequence

from uav_tl.registry import Registry, choice_names

RANGE = "uav_tl.range"  # the field-metadata key


class ConfigRangeError(ValueError):
    """A setting lies outside its allowed range."""


@dataclass(frozen=True)
class Range:
    ge: Optional[float] = None
    gt: Optional[float] = None
    le: Optional[float] = None
    lt: Optional[float] = None
    choices: Optional[tuple] = None

    @property
    def allowed(self) -> Optional[tuple]:
        """The allowed values now (a registry among the choices contributes what is registered)."""
        return None if self.choices is None else choice_names(self.choices)

    def describe(self) -> str:
        if self.choices is not None:
            return f"one of {', '.join(map(str, self.allowed))}"
        low = (
            None
            if self.ge is None and self.gt is None
            else ("[" if self.ge is not None else "(", _num(self.ge if self.ge is not None else self.gt))
        )
        high = (
            None
            if self.le is None and self.lt is None
            else (_num(self.le if self.le is not None else self.lt), "]" if self.le is not None else ")")
        )
        if low and high:
            return f"{low[0]}{low[1]}, {high[0]}{high[1]}"
        if low:
            return f"{'>=' if low[0] == '[' else '>'} {low[1]}"
        if high:
            return f"{'<=' if high[1] == ']' else '<'} {high[0]}"
        return "any finite value"

    def error(self, value: Any) -> Optional[str]:
        """Why ``value`` is outside this range, or None."""
        if self.choices is not None:
            return None if value in self.allowed else f"is not {self.describe()}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None  # the type is the schema's business (OmegaConf checks it)
        if (
            (self.ge is not None and not value >= self.ge)
            or (self.gt is not None and not value > self.gt)
            or (self.le is not None and not value <= self.le)
            or (self.lt is not None and not value < self.lt)
        ):
            return f"is outside its range {self.describe()}"
        return None

    def json_schema(self) -> dict:
        out: dict = {}
        if self.choices is not None:
            out["enum"] = list(self.allowed)
        for name, key in (("ge", "minimum"), ("gt", "exclusiveMinimum"), ("le", "maximum"), ("lt", "exclusiveMaximum")):
            if getattr(self, name) is not None:
                out[key] = getattr(self, name)
        return out


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def bounded(
    default: Any = dataclasses.MISSING,
    *,
    factory: Any = dataclasses.MISSING,
    ge: Optional[float] = None,
    gt: Optional[float] = None,
    le: Optional[float] = None,
    lt: Optional[float] = None,
    choices: Optional[Sequence] = None,
) -> Any:
    """A dataclass field with an allowed range (for a list: the range of each element)."""
    if isinstance(choices, Registry):
        choices = (choices,)  # kept as the registry: what is registered when a value is checked
    rng = Range(ge=ge, gt=gt, le=le, lt=lt, choices=tuple(choices) if choices is not None else None)
    return dataclasses.field(default=default, default_factory=factory, metadata={RANGE: rng})


def field_range(f: dataclasses.Field) -> Optional[Range]:
    return f.metadata.get(RANGE)


def range_errors(cfg: Any, prefix: str = "") -> list[str]:
    """Every setting of ``cfg`` (a config dataclass, nested ones included) outside its range, as
    ``"key=value is outside its range ..."``."""
    out: list[str] = []
    for f in dataclasses.fields(cfg):
        key, value = f"{prefix}{f.name}", getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out += range_errors(value, key + ".")
            continue
        if isinstance(value, dict) and any(dataclasses.is_dataclass(v) for v in value.values()):
            for name, item in value.items():
                out += range_errors(item, f"{key}.{name}.") if dataclasses.is_dataclass(item) else []
            continue
        rng = field_range(f)
        items = list(value) if isinstance(value, (list, tuple)) else [value]
        for item in items:
            if isinstance(item, float) and not math.isfinite(item):
                out.append(f"{key}={item!r} is not a finite number")
                break
            why = rng.error(item) if rng is not None and item is not None else None
            if why:
                shown = repr(value) if item is value else f"{value!r} (element {item!r})"
                out.append(f"{key}={shown} {why}")
                break
    extra = getattr(cfg, "range_errors", None)
    if callable(extra) and not out:  # rules across fields assume each field is in range
        out += [f"{prefix}{e}" for e in extra()]
    return out


def check_ranges(cfg: Any, prefix: str = "") -> None:
    """Raise :class:`ConfigRangeError` (one line, every bad setting) if any setting of ``cfg`` is
    outside its range."""
    errors = range_errors(cfg, prefix)
    if errors:
        raise ConfigRangeError("; ".join(errors))


def available_memory_bytes() -> int | None:
    """Memory the kernel says a new allocation can get without swapping (None if unknown)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:,.1f} GiB"
