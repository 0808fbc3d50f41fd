"""Lazy exports of a package (PEP 562): its names are imported from their modules on first use.

A package's ``__init__`` lists what it exports and where each name lives::

    __getattr__, __dir__, __all__ = lazy_exports(
        __name__, {"uav_tl.env.world": ["UAVWorld"], "uav_tl.env.config": ["WorldConfig", ...]}
    )

so ``from uav_tl.env import WorldConfig`` imports :mod:`uav_tl.env.config` only, and importing
any of the package's modules (the light typed configs the command line reads) no longer loads
the heavy ones (torch, TorchRL, SciPy) behind its other names.

A name that is also one of the package's modules (``uav_tl.transfer.similarity``, the function,
and ``uav_tl.transfer.similarity``, its module) is imported at once: loading the module binds
the module to that name on the package, which a lazy name would then never replace.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from typing import Any, Callable, Mapping, Sequence


def lazy_exports(
    package: str, exports: Mapping[str, Sequence[str]]
) -> tuple[Callable[[str], Any], Callable[[], list[str]], list[str]]:
    """The ``__getattr__``, ``__dir__`` and ``__all__`` of ``package``, which exports the names listed
    under each module of ``exports`` (``{module: [name, ...]}``); a name is imported once and kept on
    the package."""
    where = {name: module for module, names in exports.items() for name in names}

    def __getattr__(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *where})

    submodules = {m.name for m in pkgutil.iter_modules(sys.modules[package].__path__)}
    for name in sorted(submodules & set(where)):
        __getattr__(name)
    return __getattr__, __dir__, sorted(where)


__all__ = ["lazy_exports"]
