"""uav-tl: adaptive UAV trajectory optimisation in O-RAN.

Pipeline, one subpackage each: cities -> radio maps -> env -> agent -> training.
"""

from pathlib import Path

__version__ = "0.1.0"


def _conf_dir() -> Path:
    """The Hydra config folder: shipped inside the package by a wheel (``uav_tl/conf``), or the
    repository's top-level ``conf/`` in a source checkout and an editable install."""
    package = Path(__file__).resolve().parent
    shipped = package / "conf"
    return shipped if (shipped / "config.yaml").is_file() else package.parent / "conf"


CONF_DIR = _conf_dir()
