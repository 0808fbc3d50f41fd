"""Names that become parts of paths: one rule, checked wherever a name is used.

A city's name names its run folder (``outputs/<city>/...``), its logs, its radio-map cache file
(``<cache>/<city>-<key>.npz``) and its library entries, so ``city.name=../../x`` would write outside
every root. A name must be a safe slug: :data:`SAFE_NAME` (a letter or digit, then letters,
digits, ``_``, ``.`` and ``-``; at most 64 characters; no ``/``, no leading dot). Every built-in
city, every name :func:`uav_tl.cities.osm.osm_city_name` derives from a file and the O-RAN
service's city names (``CityName`` in :mod:`uav_tl.oran.schemas`, which uses this pattern) fit it.

The command lines check a run's city name before Hydra creates its run folder
(:func:`uav_tl.train.main`); the city's config, the ``City`` itself, the radio-map cache and the
library check it again where they use it. Nothing here imports more than ``re``.
"""

from __future__ import annotations

import re

SAFE_NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}"
SAFE_NAME = re.compile(SAFE_NAME_PATTERN)


class UnsafeName(ValueError):
    """A name that cannot be used as a part of a path."""


def name_error(key: str, name) -> str | None:
    """Why ``name`` (the value of ``key``) is not a safe name, in one line; None if it is one."""
    if isinstance(name, str) and SAFE_NAME.fullmatch(name):
        return None
    return (
        f"{key}={name!r} is not a usable name: it names folders and files, so it must be 1 to 64 letters, digits, "
        "'_', '.' or '-', starting with a letter or a digit (no '/')"
    )


def check_name(key: str, name, error: type[Exception] = UnsafeName) -> str:
    """``name`` if it is safe; else ``error`` (one line, from :func:`name_error`)."""
    if why := name_error(key, name):
        raise error(why)
    return name
