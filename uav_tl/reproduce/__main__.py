"""``python -m uav_tl.reproduce [preset=quick|paper|smoke] [out=DIR] [jobs=2] [tracker=wandb|csv]``.

Runs (or resumes) the paper's protocol into ``out`` (default ``outputs/reproduce/<preset>``) and
writes ``report.md`` / ``report.html`` there with its tables and figures. ``report_only=true``
rewrites the report from the runs that are there.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from uav_tl.reproduce.config import ReproduceConfig, register

CONF_DIR = Path(__file__).resolve().parent.parent.parent / "conf"
register()


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="reproduce")
def main(cfg: DictConfig) -> None:
    from uav_tl.reproduce.protocol import Protocol, ProtocolError
    from uav_tl.reproduce.report import write_report

    rc: ReproduceConfig = OmegaConf.to_object(cfg)
    try:
        protocol = Protocol(rc)
        if not rc.report_only:
            protocol.run()
        path = write_report(protocol)
    except ProtocolError as err:
        raise SystemExit(f"uav-tl: {err}") from None
    print(f"[reproduce] report: {path}", flush=True)
    if protocol.failed:
        sys.exit(f"uav-tl: {len(protocol.failed)} run(s) failed; the report leaves them out")


if __name__ == "__main__":
    main()
