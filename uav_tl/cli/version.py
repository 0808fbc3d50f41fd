"""``--version`` of every command: uav-tl's version, with Hydra's and Python's.

A Hydra app's own ``--version`` prints Hydra's version only; the commands answer it themselves,
before Hydra (and before any plugin or config is loaded)::

    $ uav-tl-train --version
    uav-tl 0.1.0 (Hydra 1.3.2, Python 3.11.7)

An argparse command takes it as ``ap.add_argument("--version", action="version", version=version_line())``.
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata

import uav_tl


def version_line() -> str:
    try:
        hydra = metadata.version("hydra-core")
    except metadata.PackageNotFoundError:  # pragma: no cover - a dependency
        hydra = "not installed"
    return f"uav-tl {uav_tl.__version__} (Hydra {hydra}, Python {platform.python_version()})"


def exit_on_version(argv: list[str]) -> None:
    """Print :func:`version_line` and exit if ``argv`` asks for ``--version`` (as Hydra's flag does, anywhere)."""
    if "--version" in argv:
        print(version_line())
        sys.exit(0)
