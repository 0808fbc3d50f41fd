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

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from uav_tl import CONF_DIR
from uav_tl.cli.config_errors import config_error, load_plugins_or_exit
from uav_tl.cli.hydra_compat import share_config_store
from uav_tl.cli.version import exit_on_version
from uav_tl.config import register_configs
from uav_tl.ranges import range_errors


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

    obj = OmegaConf.to_object(cfg)
    errors = range_errors(obj)  # before anything is built
    own = [e for e in errors if not _interpolated(cfg, e.split("=", 1)[0])]
    errors = (own or errors) + city_config_errors(obj.city)  # a value copied by ${...}: under the key the user set
    if errors:
        raise SystemExit(f"uav-tl: {'; '.join(errors)}")


def run(cfg: DictConfig) -> dict:
    # heavy imports after Hydra has parsed the command line
    from uav_tl.atomic import StorageError, write_text
    from uav_tl.library import LibraryError, LibraryMissing
    from uav_tl.lock import FolderLocked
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
    print(
        f"[uav-tl] {results['city']} / {results['strategy']}{origin} / seed {results['seed']}: "
        f"T_adapt = {results['t_adapt_episodes']} episodes; results in {run_dir}"
    )
    return results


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
    if error := config_error("config", argv):
        sys.exit(f"uav-tl: {error}")
    sys.argv = [sys.argv[0], *argv]
    _hydra_main()


if __name__ == "__main__":
    main()
