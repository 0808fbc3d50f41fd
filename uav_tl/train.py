"""Entry point: ``python -m uav_tl.train +strategy=scratch city=synthetic_a``.

``strategy=<name>`` (without the ``+``) works too. Multirun:
``python -m uav_tl.train -m +strategy=scratch city=synthetic_a,synthetic_b seed=0,1,2``
(add ``hydra/launcher=joblib hydra.launcher.n_jobs=2`` to run two at a time). Several cities in
one run (a generalist, docs/generalist.md):
``python -m uav_tl.train +strategy=scratch +experiment=generalist city=[york,ottawa]`` (``cities=[...]``).

Installed, the same command is ``uav-tl-train``. Hydra's flags that print instead of running
(``--help``, ``--hydra-help``, ``--cfg``, ``--info``, ``--shell-completion``) need no strategy;
``--version`` prints uav-tl's version (and Hydra's). Shell completion works through the console
script: ``eval "$(uav-tl-train -sc install=bash)"``. Importing this module stays cheap (no torch):
the run's heavy imports are in :func:`run`.
"""

from __future__ import annotations

import copy
import sys
from contextlib import contextmanager, suppress
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict, read_write
from omegaconf.errors import OmegaConfBaseException

from uav_tl import CONF_DIR
from uav_tl.atomic import StorageError, write_bytes, write_text
from uav_tl.cli.config_errors import composed, load_plugins_or_exit
from uav_tl.cli.hydra_compat import share_config_store
from uav_tl.cli.version import exit_on_version
from uav_tl.config import register_configs
from uav_tl.lock import FolderLock, FolderLocked, drop_handed_over
from uav_tl.names import name_error
from uav_tl.ranges import range_errors

JOB_NAME = "train"  # Hydra's name of this job (its log file, train.log): the module's name
RUN_DIR_HINT = "choose another hydra.run.dir"
# what Hydra writes into the run folder before the run can report anything (.hydra/*.yaml, the
# first lines of train.log: about 20 kB), with room to spare; written first as ROOM_PROBE
ROOM_BYTES = 64 * 1024
ROOM_PROBE = ".uav-tl-room-probe"


def strategies() -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / "strategy").glob("*.yaml"))


def normalise_argv(argv: list[str]) -> list[str]:
    """``strategy=x`` -> ``+strategy=x``: ``strategy`` is not in conf/config.yaml's defaults list (with it there,
    ``+strategy=`` fails with "Multiple values for strategy"), so Hydra accepts it only as an addition.
    ``city=[a,b,...]`` -> ``cities=[a,b,...]``: a list of cities is a run over several (Hydra would
    otherwise merge the options of the ``city`` group into one city, the last one winning)."""
    return ["+" + a if a.startswith("strategy=") else "cities=" + a[5:] if a.startswith("city=[") else a for a in argv]


def has_strategy(argv: list[str]) -> bool:
    return any(a.lstrip("+").startswith("strategy=") for a in argv)


# Hydra's flags that print something (help, a config, information, shell completion) instead of running
SHOWING_FLAGS = ("-h", "--help", "--hydra-help", "-c", "--cfg", "-i", "--info", "-sc", "--shell-completion")


def runs(argv: list[str]) -> bool:
    """Whether Hydra runs the app with these arguments (only a run needs a strategy)."""
    return not any(a.split("=", 1)[0] in SHOWING_FLAGS for a in argv)


def unknown_keys(cfg: DictConfig, schema: DictConfig, prefix: str = "") -> list[str]:
    """Keys in ``cfg`` that the schema does not declare (``+agent.typo=1`` slips past Hydra)."""
    out = []
    for key in cfg.keys():
        path = f"{prefix}{key}"
        if key not in schema:
            out.append(path)
        elif OmegaConf.is_dict(cfg[key]) and OmegaConf.is_dict(schema[key]):
            out += unknown_keys(cfg[key], schema[key], path + ".")
    return out


def _interpolated(cfg: DictConfig, key: str) -> bool:
    *parent, leaf = key.split(".")
    node = OmegaConf.select(cfg, ".".join(parent)) if parent else cfg
    return isinstance(node, DictConfig) and leaf in node and OmegaConf.is_interpolation(node, leaf)


def check_config(cfg: DictConfig) -> None:
    from uav_tl.transfer import ExperimentConfig

    extra = unknown_keys(cfg, OmegaConf.structured(ExperimentConfig))
    if extra:
        raise SystemExit(f"uav-tl: unknown config key(s): {', '.join(extra)} (check the spelling)")
    missing = OmegaConf.missing_keys(cfg)
    if missing:
        raise SystemExit(f"uav-tl: missing config values: {', '.join(sorted(missing))}")
    from uav_tl.cities.catalog import city_config_errors
    from uav_tl.training.device import device_error

    obj = OmegaConf.to_object(cfg)
    errors = range_errors(obj)  # before anything is built
    own = [e for e in errors if not _interpolated(cfg, e.split("=", 1)[0])]
    errors = (own or errors) + city_config_errors(obj.city)  # a value copied by ${...}: under the key the user set
    errors += [why] if (why := device_error(obj.device)) else []
    if errors:
        raise SystemExit(f"uav-tl: {'; '.join(errors)}")


def run(cfg: DictConfig) -> dict:
    # heavy imports after Hydra has parsed the command line
    from uav_tl.library import LibraryError, LibraryMissing
    from uav_tl.radio import RadioMapError
    from uav_tl.sionna_runtime import RayTracerUnavailable
    from uav_tl.training import CheckpointError
    from uav_tl.transfer.strategies import run_experiment

    check_config(cfg)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_text(run_dir / "config.resolved.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        results = run_experiment(OmegaConf.to_object(cfg), run_dir)
    except (
        ValueError,
        CheckpointError,
        RadioMapError,
        RayTracerUnavailable,
        LibraryMissing,
        LibraryError,
        FolderLocked,
        StorageError,
    ) as err:
        raise SystemExit(f"uav-tl: {err}") from None
    except PermissionError as err:
        raise SystemExit(
            f"uav-tl: cannot write {err.filename} ({err.strerror}); choose another hydra.run.dir"
        ) from None
    source = results.get("source")
    origin = f" from {source['label']}" if source else ""
    diverged = results.get("diverged")
    print(
        f"[uav-tl] {results['city']} / {results['strategy']}{origin} / seed {results['seed']}: "
        f"T_adapt = {results['t_adapt_episodes']} episodes"
        + (f" (training DIVERGED at episode {diverged['episodes']} and stopped)" if diverged else "")
        + f"; results in {run_dir}"
    )
    return results


@contextmanager
def as_hydra_sees_it(cfg: DictConfig):
    """Hydra's config set to ``cfg`` (a composition with its ``hydra`` node) while the block runs,
    so that ``${hydra:...}`` resolves as in Hydra's run; restored after."""
    hydra_config = HydraConfig.instance()
    before = hydra_config.cfg
    try:
        hydra_config.set_config(copy.deepcopy(cfg))
        yield
    finally:
        hydra_config.cfg = before


def planned_run_dir(cfg: DictConfig) -> str | None:
    """The run folder Hydra will create for this config (``hydra.run.dir`` resolved as Hydra resolves
    it); None where it cannot be resolved outside Hydra's run (Hydra then reports it)."""
    try:
        with as_hydra_sees_it(cfg):
            return str(OmegaConf.select(cfg, "hydra.run.dir"))
    except (OmegaConfBaseException, ValueError, AssertionError):
        return None


def _hydra_value(text: str) -> str | None:
    """``text`` as a quoted value of a Hydra override (None if it has characters that would need escaping)."""
    return None if any(c in text for c in "'\\$") else f"'{text}'"


def claim_run_dir(cfg: DictConfig, argv: list[str]) -> tuple[str | None, list[str]]:
    """What Hydra must not get to before it creates and writes the run folder: the config is checked
    (:func:`check_config`: a city's name that would put the folder elsewhere, ranges, ...), and the
    folder's lock is taken and handed over to the run (:meth:`uav_tl.lock.FolderLock.hand_over`), so
    a second run into a busy folder stops before Hydra writes its ``.hydra/*.yaml`` or ``train.log``
    there. The folder is then pinned on the command line (``hydra.run.dir``: a name with the time
    resolves once). SystemExit (one line) if the config is wrong or the folder busy or unwritable.
    Returns the folder locked (None: none) and the command line for Hydra."""
    task = copy.deepcopy(cfg)
    with read_write(task), open_dict(task):
        del task["hydra"]
    try:
        with as_hydra_sees_it(cfg):
            check_config(task)
    except OmegaConfBaseException:
        pass  # a value only Hydra's run resolves (${hydra:runtime...}): the run checks the config
    if OmegaConf.select(cfg, "hydra.mode") == RunMode.MULTIRUN:  # hydra.mode=MULTIRUN: no run folder
        return None, argv
    run_dir = planned_run_dir(cfg)
    if run_dir is None:
        return None, argv
    try:
        FolderLock(run_dir, hint=RUN_DIR_HINT).hand_over()
    except FolderLocked as err:
        raise SystemExit(f"uav-tl: {err}") from None
    try:
        check_room(run_dir)
    except SystemExit:
        drop_handed_over(run_dir)
        raise
    pinned = _hydra_value(run_dir)
    return run_dir, argv + ([f"hydra.run.dir={pinned}"] if pinned else [])


def check_room(run_dir: str) -> None:
    """SystemExit (one line) if the run folder cannot take :data:`ROOM_BYTES` (a full disk, a quota,
    a read-only file system): Hydra writes its ``.hydra/*.yaml`` there before the run starts, and a
    failure there is Hydra's traceback. A probe file is written and removed; nothing else is touched."""
    probe = Path(run_dir) / ROOM_PROBE
    try:
        write_bytes(probe, bytes(ROOM_BYTES))
    except StorageError as err:
        raise SystemExit(
            f"uav-tl: {err}: the run folder {run_dir} has no room for the run's files; "
            f"free some space or {RUN_DIR_HINT}"
        ) from None
    except OSError as err:
        raise SystemExit(f"uav-tl: run folder {run_dir} cannot be written ({err.strerror}); {RUN_DIR_HINT}") from None
    finally:
        with suppress(OSError):
            probe.unlink(missing_ok=True)


# settings whose values name the run's folders (hydra.run.dir, hydra.sweep.subdir)
NAMED_BY = ("city.name", "strategy.name")


def sweep_name_error(argv: list[str]) -> str | None:
    """A multirun's (``-m``) values of :data:`NAMED_BY` that are not safe names, in one line (None:
    none); each job's config is checked in full when it starts, but Hydra creates its folder first."""
    try:
        overrides = OverridesParser.create().parse_overrides([a for a in argv if not a.startswith("-")])
    except HydraException:
        return None  # Hydra reports it
    for o in overrides:
        if o.key_or_group.lstrip("+~") not in NAMED_BY or o.is_delete():
            continue
        values = list(o.sweep_string_iterator()) if o.is_sweep_override() else [o.get_value_element_as_str()]
        for value in values:
            if why := name_error(o.key_or_group.lstrip("+~"), value):
                return why
    return None


register_configs()
_hydra_main = hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")(run)


def main() -> None:
    argv = sys.argv[1:]
    exit_on_version(argv)  # before Hydra, whose --version is its own
    share_config_store()  # --help and shell completion list groups without copying the schema each time
    load_plugins_or_exit()
    if runs(argv) and not has_strategy(argv):
        sys.exit(f"uav-tl: choose a strategy, e.g. +strategy=scratch. Available: {', '.join(strategies())}")
    argv = normalise_argv(argv)
    cfg, error = composed("config", argv, job_name=JOB_NAME)
    if error:
        sys.exit(f"uav-tl: {error}")
    run_dir = None
    if cfg is not None:  # one run, without Hydra's flags: checked and its folder locked before Hydra writes
        run_dir, argv = claim_run_dir(cfg, argv)
    elif error := sweep_name_error(argv):
        sys.exit(f"uav-tl: {error}")
    sys.argv = [sys.argv[0], *argv]
    try:
        _hydra_main()
    finally:
        if run_dir is not None:
            drop_handed_over(run_dir)  # the run stopped before it began: nothing adopted the lock


if __name__ == "__main__":
    main()
