"""``python -m uav_tl.continual new_city=york [cl=paper] [cl.weighting=equal]``: M_G -> M_G^{k+1}."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from uav_tl import CONF_DIR
from uav_tl.cli.config_errors import composed, load_plugins_or_exit
from uav_tl.cli.hydra_compat import share_config_store
from uav_tl.cli.version import exit_on_version
from uav_tl.continual.config import CLConfig
from uav_tl.names import name_error
from uav_tl.ranges import range_errors


@dataclass
class ContinualRunConfig:
    new_city: str = "york"
    seed: int = 0
    library_path: Optional[str] = None
    cl: CLConfig = field(default_factory=CLConfig)


ConfigStore.instance().store(name="continual_schema", node=ContinualRunConfig)


def main() -> None:
    exit_on_version(sys.argv[1:])  # before Hydra, whose --version is its own
    share_config_store()
    load_plugins_or_exit()
    cfg, error = composed("continual", sys.argv[1:])
    if cfg is not None:  # new_city and cl.weighting name the run folder: checked before Hydra makes it
        error = name_error("new_city", cfg.new_city) or "; ".join(range_errors(OmegaConf.to_object(cfg))) or None
    if error:
        sys.exit(f"uav-tl: {error}")
    _run()


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="continual")
def _run(cfg) -> None:
    from uav_tl.continual.fedavg import AggregationError
    from uav_tl.continual.rapp import update_fallback
    from uav_tl.library import LibraryError, LibraryMissing, open_library

    run = OmegaConf.to_object(cfg)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        entry = update_fallback(
            run.new_city, cl=run.cl, library=open_library(run.library_path), seed=run.seed, run_dir=run_dir
        )
    except (LibraryMissing, LibraryError, AggregationError, ValueError) as err:
        raise SystemExit(f"uav-tl: {err}") from None
    (run_dir / "results.json").write_text(
        json.dumps({"entry": entry.id, "version": entry.version, "parent": entry.parent_id, **entry.extra}, indent=2)
    )
    print(
        f"[uav-tl] M_G v{entry.version} (+{run.new_city}, similarity {entry.extra['similarity']:.3f}, "
        f"w0 {entry.extra['w0']:.3f}): results in {run_dir}"
    )


if __name__ == "__main__":
    main()
