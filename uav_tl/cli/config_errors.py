"""Config errors of the Hydra commands in one line.

Hydra reports a bad override over several lines (the options, its search path, a hint to set
``HYDRA_FULL_ERROR``). Each command composes its config with :func:`config_error` first and
stops with ``uav-tl: <one line>`` instead. Runs with Hydra's own flags (``--help``, ``--cfg``,
``-m``, ...) are left to Hydra.
"""

from __future__ import annotations

from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from uav_tl.config import compose_config
from uav_tl.registry import PluginError, load_plugins


def load_plugins_or_exit() -> None:
    """Import the extensions (:func:`uav_tl.registry.load_plugins`) before any config is checked;
    a broken one stops the command in one line."""
    try:
        load_plugins()
    except PluginError as err:
        raise SystemExit(f"uav-tl: {err}") from None


def config_error(config_name: str, argv: list[str]) -> str | None:
    """The config error Hydra would report for these command-line overrides, in one line; None if
    there is none."""
    return composed(config_name, argv)[1]


def composed(config_name: str, argv: list[str], job_name: str | None = None) -> tuple[DictConfig | None, str | None]:
    """The config these command-line overrides compose to, and the error Hydra would report for them
    in one line: ``(config, None)`` or ``(None, error)``; ``(None, None)`` for a command line with
    Hydra's flags, left to Hydra. With ``job_name`` (the command's), the config has its ``hydra``
    node, as Hydra's run sees it (its run folder, ``hydra.run.dir``)."""
    if any(a.startswith("-") for a in argv):
        return None, None
    try:
        return compose_config(config_name, argv, return_hydra_config=job_name is not None, job_name=job_name), None
    except MissingConfigException as err:  # an option group's value without a conf/<group>/<value>.yaml
        group, _, value = (err.missing_cfg_file or "").rpartition("/")
        if group and err.options is not None:
            return None, f"unknown {group} {value!r} (available: {', '.join(err.options)})"
        return None, _one_line(err)
    except (HydraException, OmegaConfBaseException) as err:  # bad keys, values, override syntax
        return None, _one_line(err)


def _one_line(err: BaseException) -> str:
    """The error's lines and the first line of its cause (where the detail often is), joined by '; '."""
    lines = [line.strip().rstrip(".") for line in str(err).splitlines() if line.strip()]
    cause = [line.strip().rstrip(".") for line in str(err.__cause__ or "").splitlines() if line.strip()]
    if cause and cause[0] not in lines:
        lines.append(cause[0])
    return "; ".join(lines)
