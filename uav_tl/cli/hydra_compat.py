"""Hydra 1.3's cost of listing config groups, and the upstream fix applied to it.

Hydra 1.3's structured config source keeps the ``ConfigStore`` singleton as an attribute, and
Hydra deep-copies its config repository (sources included) each time it lists the options of a
group. ``--help`` lists every group's options about 100 times, and the store holds uav-tl's whole
schema (``uav_tl_schema``) besides Hydra's own configs: ~20 ms a copy, well over a second of
a ``--help`` on this project's 2-core machines; shell completion pays the same per group it lists.

Hydra fixed it upstream (facebookresearch/hydra #2928, "Use latest configstore singleton instead
of storing it", merged after 1.3.x): a source reads the live singleton at each use, so a copied
repository no longer copies the store. :func:`share_config_store` gives the installed Hydra the
same effect, as narrowly as it can: a deep copy of a structured config source shares the store
(the singleton) and copies the rest. Nothing else changes: the source keeps its ``store``
attribute, so a source pickled for a launcher's worker process (joblib, submitit) is the same as
without the fix, and every ``ConfigStore.load`` still returns a deep copy of the node it loads.
"""

from __future__ import annotations

import copy

from hydra.core.plugins import Plugins
from hydra.plugins.config_source import ConfigSource


def _deepcopy_sharing_the_store(source: ConfigSource, memo: dict) -> ConfigSource:
    new = copy.copy(source)
    memo[id(source)] = new
    for key, value in vars(source).items():
        if key != "store":
            setattr(new, key, copy.deepcopy(value, memo))
    return new


def share_config_store() -> None:
    """Let deep copies of Hydra's structured config sources share the ``ConfigStore`` (idempotent)."""
    # Plugins.instance() discovers Hydra's core plugins (importing their modules anew): the
    # classes to change are the ones it registered, which every config repository builds from
    for source in Plugins.instance().discover(ConfigSource):
        if source.scheme() == "structured" and "__deepcopy__" not in vars(source):
            source.__deepcopy__ = _deepcopy_sharing_the_store
