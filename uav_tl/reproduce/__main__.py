"""``python -m uav_tl.reproduce [preset=quick|paper|smoke] [out=DIR] [jobs=2] [tracker=wandb|csv]``.

Runs (or resumes) the paper's protocol into ``out`` (default ``outputs/reproduce/<preset>``) and
writes ``report.md`` / ``report.html`` there with its tables and figures. ``report_only=true``
rewrites the report from the runs that are there.
"""

from __future__ import annotations

import signal
import sys

import hydra
from omegaconf import DictConfig, OmegaConf

from uav_tl import CONF_DIR
from uav_tl.cli.config_errors import composed, load_plugins_or_exit
from uav_tl.cli.hydra_compat import share_config_store
from uav_tl.cli.version import exit_on_version
from uav_tl.names import name_error
from uav_tl.reproduce.config import ReproduceConfig, register

register()


def name_errors(cfg: DictConfig) -> list[str]:
    """The names of the protocol that name its folders and files and are not safe names: the preset's
    (``out``'s default), its experiments' (``<out>/<experiment>``) and their cities' (run folders,
    radio-map cache files, library entries). Checked before Hydra creates its folder."""
    preset = cfg.preset
    errors = [name_error("preset.name", preset.name)]
    for name, exp in preset.experiments.items():
        key = f"preset.experiments.{name}"
        errors += [name_error("preset.experiments", name)]
        errors += [name_error(f"{key}.{what}", c) for what in ("library", "new_cities") for c in exp[what]]
        errors += [name_error(f"{key}.mg_city", exp.mg_city)]
    return [e for e in errors if e]


def main() -> None:
    exit_on_version(sys.argv[1:])  # before Hydra, whose --version is its own
    share_config_store()
    load_plugins_or_exit()
    cfg, error = composed("reproduce", sys.argv[1:])
    if cfg is not None:
        error = "; ".join(name_errors(cfg)) or None
    if error:
        sys.exit(f"uav-tl: {error}")
    _run()


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="reproduce")
def _run(cfg: DictConfig) -> None:
    from uav_tl.reproduce.protocol import Protocol, ProtocolError
    from uav_tl.reproduce.report import write_report

    for sig in (signal.SIGTERM, signal.SIGHUP):  # kill, or the terminal closed: the runs are stopped and resumable
        signal.signal(sig, lambda *_: sys.exit("uav-tl: stopped; run the same command again to resume"))
    rc: ReproduceConfig = OmegaConf.to_object(cfg)
    try:
        protocol = Protocol(rc)
        if not rc.report_only:
            protocol.run()
        elif not (protocol.out / "manifest.json").exists():
            raise ProtocolError(
                f"report_only=true: {protocol.out} holds no protocol run; run without report_only first"
            )
        else:
            protocol.check_manifest()
        path = write_report(protocol)
    except ProtocolError as err:
        raise SystemExit(f"uav-tl: {err}") from None
    print(f"[reproduce] report: {path}", flush=True)
    if protocol.failed:
        sys.exit(f"uav-tl: {len(protocol.failed)} run(s) failed; the report leaves them out")


if __name__ == "__main__":
    main()
