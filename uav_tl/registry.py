"""Registries: one small pattern for every name a config picks an implementation by.

A :class:`Registry` maps names to implementations of one kind: Q-networks (``agent.network``),
strategies (``strategy.name``), city sources (``city.source``), radio channels
(``radio.channel``) and logger backends (``logger.backends``). Each package declares its registry
beside the typed config whose field names it (``uav_tl.agent.config``, ``uav_tl.radio.config``,
``uav_tl.training.config``, ``uav_tl.transfer.config``, ``uav_tl.cities.catalog``) and lists its
built-in entries there, as ``"module:attribute"`` where the implementation is heavy (the command
line checks names without importing torch). Adding one is a module with the implementation, one
``register`` line and, for Hydra, its YAML (``docs/extending.md`` shows each with a real example)::

    from uav_tl.training import LOGGERS

    @LOGGERS.register("jsonl")
    def jsonl_logger(cfg, run_dir, exp_name, config):
        ...

An entry may be given as ``"package.module:attribute"``, imported the first time it is used:
optional heavy dependencies (Sionna RT, wandb) are then imported only by the runs that pick them.

Unknown names fail in one line that lists the known ones; a config field whose allowed values
are a registry (``bounded(choices=REGISTRY)``) accepts whatever is registered when it is checked.

Extensions outside this package register themselves when imported; the command-line tools
import them first (:func:`load_plugins`): every module an installed package declares under the
``uav_tl.plugins`` entry-point group, and the modules named in ``$UAV_TL_PLUGINS``
(comma-separated), so ``UAV_TL_PLUGINS=my_ext python -m uav_tl.train logger.backends=[csv,jsonl]``
runs with ``my_ext``'s logger.
"""

from __future__ import annotations

import importlib
import os
from importlib import metadata
from typing import Any, Generic, Iterator, Optional, TypeVar

T = TypeVar("T")


class UnknownName(ValueError):
    """A config names an implementation that is not registered."""


class Registry(Generic[T]):
    """``traits``: per name, what the code outside the implementation needs to know about an entry
    (e.g. a strategy's ``starts_from``), so that it asks the registry by trait instead of listing
    names of its own (:meth:`traits`, :meth:`named`, :meth:`one`)."""

    def __init__(self, kind: str, entries: Optional[dict[str, Any]] = None, traits: Optional[dict[str, dict]] = None):
        self.kind = kind
        self._entries: dict[str, Any] = {}
        self._traits: dict[str, dict] = {}
        for name, entry in (entries or {}).items():
            self.register(name, entry, **(traits or {}).get(name, {}))

    def register(self, name: str, entry: Any = None, *, replace: bool = False, **traits: Any) -> Any:
        """Register ``entry`` under ``name`` (with its ``traits``); without ``entry``, a decorator that
        registers what it decorates. A name registered already is refused unless ``replace=True`` (an
        extension overriding a built-in)."""
        if entry is None:
            return lambda obj: self.register(name, obj, replace=replace, **traits)
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"a {self.kind} name must be an identifier, got {name!r}")
        if name in self._entries and not replace:
            raise ValueError(f"{self.kind} {name!r} is registered already (pass replace=True to override it)")
        self._entries[name] = entry
        self._traits[name] = dict(traits)
        return entry

    def traits(self, name: str) -> dict:
        """The traits ``name`` was registered with (empty for an entry registered without any)."""
        if name not in self._entries:
            raise UnknownName(f"unknown {self.kind} {name!r} (available: {', '.join(self.names())})")
        return dict(self._traits[name])

    def named(self, **traits: Any) -> tuple[str, ...]:
        """The names whose traits include all of ``traits``, in registration order."""
        return tuple(n for n in self._entries if all(self._traits[n].get(k) == v for k, v in traits.items()))

    def one(self, **traits: Any) -> str:
        """The one name with ``traits`` (e.g. the strategy that starts from nothing)."""
        names = self.named(**traits)
        if len(names) != 1:
            raise LookupError(f"{len(names)} {self.kind} entries have {traits} ({', '.join(names) or 'none'}), not one")
        return names[0]

    def get(self, name: str) -> T:
        """The implementation registered as ``name`` (a lazy ``"module:attr"`` entry is imported now)."""
        if name not in self._entries:
            raise UnknownName(f"unknown {self.kind} {name!r} (available: {', '.join(self.names())})")
        entry = self._entries[name]
        if isinstance(entry, str):
            module, _, attr = entry.partition(":")
            entry = getattr(importlib.import_module(module), attr)
            self._entries[name] = entry
        return entry

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self.names())})"


PLUGINS_ENV = "UAV_TL_PLUGINS"
PLUGIN_GROUP = "uav_tl.plugins"


class PluginError(ImportError):
    """A plugin module could not be imported."""


def load_plugins() -> list[str]:
    """Import every plugin module (entry points of group ``uav_tl.plugins``, then ``$UAV_TL_PLUGINS``);
    returns their names. A plugin that fails to import is a :class:`PluginError` in one line."""
    names = [ep.value.partition(":")[0] for ep in metadata.entry_points(group=PLUGIN_GROUP)]
    names += [n.strip() for n in os.environ.get(PLUGINS_ENV, "").split(",") if n.strip()]
    for name in names:
        try:
            importlib.import_module(name)
        except Exception as err:  # a plugin's own error, whatever it is: one line naming the plugin
            where = f"${PLUGINS_ENV}" if name in os.environ.get(PLUGINS_ENV, "") else f"entry point {PLUGIN_GROUP}"
            raise PluginError(f"plugin {name!r} (from {where}) failed to import: {type(err).__name__}: {err}") from None
    return names


def choice_names(choices: Any) -> tuple:
    """The allowed values of a config field: strings and the names of registries, in order."""
    out: list = []
    for c in choices if isinstance(choices, (tuple, list)) else (choices,):
        out.extend(c.names() if isinstance(c, Registry) else [c])
    return tuple(out)


__all__ = ["PLUGINS_ENV", "PluginError", "Registry", "UnknownName", "choice_names", "load_plugins"]
