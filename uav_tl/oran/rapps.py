"""The Non-RT RIC's rApps (docs/method.md §6): what a job runs, inside its worker process.

* TL rApp (:func:`run_tl`): fine-tune the chosen source model in the new city
  (:class:`~uav_tl.training.Experiment`, the transfer recipe of ``uav_tl.transfer``), register
  the result in the library and record the run in its transfer history.
* CL rApp (:func:`run_cl`): fold the city's model into M_G
  (:func:`uav_tl.continual.rapp.update_fallback`), which stores the new M_G version.

:func:`tl_config` and :func:`cl_config` check a job's settings; the service calls them when a
job is submitted (a bad override is a 422 then, not a failed job later).
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Optional

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from uav_tl.agent import canonical_signature, network_signature_for
from uav_tl.config import compose_experiment
from uav_tl.continual.config import CLConfig
from uav_tl.continual.rapp import update_fallback
from uav_tl.library import open_library
from uav_tl.oran.errors import Invalid
from uav_tl.oran.schemas import CL_FIELDS, TL_RESERVED, override_keys, value_error
from uav_tl.ranges import range_errors
from uav_tl.training import Callback
from uav_tl.transfer.config import strategy_for
from uav_tl.transfer.strategies import StartingPoint, run_experiment


def _json_integers(value):
    """``value`` with its integral floats (JSON's 16.0, alone or in a list) as ints."""
    if isinstance(value, list):
        return [_json_integers(v) for v in value]
    return int(value) if isinstance(value, float) and value.is_integer() else value


def _merged(base, overrides: dict, what: str, which: str):
    """``base`` (a config dataclass) with ``overrides`` (dotted keys) applied; each is checked
    against the documented schema of its setting first, then by OmegaConf."""
    keys = override_keys(which)
    for key, value in overrides.items():
        if key not in keys:
            raise Invalid(f"{what} override {key}: no such setting (or one the rApp sets itself)")
        why = value_error(keys[key], value)
        if why is not None:
            raise Invalid(f"{what} override {key}={value!r}: {why}")
    cfg = OmegaConf.structured(base)
    for key, value in overrides.items():
        try:
            try:
                OmegaConf.update(cfg, key, value, merge=True)
            except OmegaConfBaseException:
                items = value if isinstance(value, list) else [value]
                if not any(isinstance(v, float) and v.is_integer() for v in items):
                    raise
                OmegaConf.update(cfg, key, _json_integers(value), merge=True)  # JSON's 16.0 is an integer too
        except OmegaConfBaseException as err:
            msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise Invalid(f"{what} override {key}={value!r}: {msg}") from None
    try:
        return OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise Invalid(f"{what} overrides: {str(err).strip().splitlines()[0]}") from None


def _in_range(cfg, what: str) -> None:
    """The job's whole config within its declared ranges (:mod:`uav_tl.ranges`), e.g. the memory
    its collections, buffer and evaluation would take."""
    errors = range_errors(cfg)
    if errors:
        raise Invalid(f"{what}: {'; '.join(errors)}")


def tl_config(params: dict, library_root: Optional[str] = None):
    """The :class:`~uav_tl.transfer.ExperimentConfig` of a TL job: what
    ``python -m uav_tl.train +strategy=<strategy> city=<city>`` runs (the same YAML groups, so the
    same budget and recipe), then the job's budget and overrides."""
    overrides = dict(params.get("overrides") or {})
    reserved = sorted(k for k in overrides if k.split(".")[0] in TL_RESERVED)
    if reserved:
        raise Invalid(
            f"TL job overrides may not set {', '.join(reserved)}: the TL rApp sets {', '.join(TL_RESERVED)} itself"
        )
    strategy = params.get("strategy") or strategy_for("most_similar")
    cfg = _merged(compose_experiment([f"+strategy={strategy}", f"city={params['city']}"]), overrides, "TL job", "tl")
    cfg.seed = int(params.get("seed", 0))
    cfg.resume = True  # a retried job continues from its checkpoint
    cfg.source = None
    decision = params.get("decision") or {}
    if "tau" in decision:  # record the policy the Near-RT RIC decided under, not the defaults
        cfg.strategy.tau = float(decision["tau"])
        for k, v in decision["weights"].items():
            setattr(cfg.strategy, f"w_{k}", float(v))
        cfg.strategy.learned_weights = decision.get("weights_mode") == "learned"
        cfg.strategy.selectable = decision.get("selectable", cfg.strategy.selectable)
    cfg.library.path = library_root
    cfg.library.register = "city"
    cfg.library.history = True
    if params.get("episodes") is not None:
        cfg.train.max_episodes = int(params["episodes"])
    if params.get("max_wall_s") is not None:
        cfg.train.max_wall_s = float(params["max_wall_s"])
    cfg.train.progress = False
    _in_range(cfg, "TL job")
    return cfg


def generalist_network() -> dict:
    """The network a TL job from a generalist builds (``+strategy=generalist``'s observation and
    agent): the generalists the Near-RT RIC may serve under the ``generalist`` fallback rule."""
    cfg = compose_experiment(["+strategy=generalist"])
    return canonical_signature(network_signature_for(cfg.agent, cfg.env))


def cl_config(params: dict):
    """The :class:`~uav_tl.continual.CLConfig` of a CL job."""
    overrides = dict(params.get("overrides") or {})
    for key in CL_FIELDS:
        if key in overrides:
            raise Invalid(f"CL job: give {key} as its own field, not as an override")
    cl = _merged(CLConfig(), overrides, "CL job", "cl")
    cl.rounds, cl.local_episodes, cl.eval_every = (int(params[k]) for k in ("rounds", "local_episodes", "eval_every"))
    _in_range(cl, "CL job")
    return cl


def _num(x) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _progress_callback(emit: Callable[[str], None]):
    class JobProgress(Callback):
        """One log line per evaluation, for the job's log."""

        def on_setup(self, exp):
            src = exp.init_label if exp.init_weights is not None else "random weights (scratch)"
            emit(
                f"TL rApp: {exp.cfg.city.name}, starting from {src}, budget {exp.cfg.train.max_episodes} episodes"
                + (f" / {exp.cfg.train.max_wall_s:g} s" if exp.cfg.train.max_wall_s else "")
            )

        def on_evaluation(self, exp, metrics):
            p = exp.curve[-1]
            emit(
                f"episode {p['episodes']}: success {_num(metrics.get('success_rate'))}, "
                f"G {_num(metrics.get('gain_share'))}, regret {_num(metrics.get('regret_ratio'))}"
                + (" (meets the criterion)" if p["passed"] else "")
            )

    return JobProgress()


def run_tl(params: dict, library_root: str, run_dir: str | Path, emit: Callable[[str], None] = print) -> dict:
    """Fine-tune ``params['source_id']`` (None: from scratch) in ``params['city']``; the result is
    registered in the library as the city's model."""
    t0 = time.perf_counter()
    cfg = tl_config(params, library_root)
    library = open_library(library_root)
    entry = weights = None
    if params.get("source_id"):
        entry = library.get(params["source_id"])
        weights = library.load_weights(entry.id)
    start = StartingPoint(cfg.strategy.name, entry, weights, dict(params.get("decision") or {}))
    r = run_experiment(cfg, run_dir, callbacks=[_progress_callback(emit)], start=start)
    final = r.get("final") or {}
    dip = r.get("finetune_dip") or {}
    made = r.get("library_entry")
    emit(
        f"TL rApp: done; T_adapt {r['t_adapt_episodes']} episodes"
        + (f"; stored as {made['city']} v{made['version']} ({made['id'][:8]})" if made else "")
    )
    return {
        "t_adapt_episodes": r["t_adapt_episodes"],
        "converged": r["converged"],
        "episodes": r["counters"]["episodes"],
        "frames": r["counters"]["frames"],
        "train_wall_s": r["counters"]["wall_s"],
        "wall_s": time.perf_counter() - t0,
        "final_success": final.get("success_rate"),
        "final_regret": final.get("regret_ratio"),
        "zero_shot_success": dip.get("zero_shot_success"),
        "model": made,
        "strategy": cfg.strategy.name,
        "source": None
        if entry is None
        else {"id": entry.id, "city": entry.city, "kind": entry.kind, "version": entry.version},
        "run_dir": str(run_dir),
    }


def _cl_progress(emit: Callable[[str], None], rounds: int) -> Callable[[dict], None]:
    """One job-log line per CL evaluation."""

    def on_evaluation(point: dict) -> None:
        emit(
            f"round {point['round']}/{rounds}: M_G success {_num(point['mg_city'].get('success_rate'))} "
            f"in its city, {_num(point['new_city'].get('success_rate'))} in the new city"
        )

    return on_evaluation


def run_cl(params: dict, library_root: str, run_dir: str | Path, emit: Callable[[str], None] = print) -> dict:
    """M_G -> M_G' with ``params['city']``'s newest best model (or M_G itself when it has none)."""
    t0 = time.perf_counter()
    cl = cl_config(params)
    library = open_library(library_root)
    before = library.fallback()
    emit(
        f"CL rApp: folding {params['city']} into M_G "
        f"(v{before.version if before else '?'}), {cl.rounds} rounds of {cl.local_episodes} local episodes"
    )
    entry = update_fallback(
        params["city"],
        cl=cl,
        library=library,
        seed=int(params.get("seed", 0)),
        run_dir=run_dir,
        on_evaluation=_cl_progress(emit, cl.rounds),
    )
    last = entry.extra["log"][-1]
    emit(
        f"CL rApp: done; M_G v{entry.version} (similarity {entry.extra['similarity']:.3f}, w0 {entry.extra['w0']:.3f})"
    )
    return {
        "model": {"id": entry.id, "city": entry.city, "kind": entry.kind, "version": entry.version},
        "previous": None if before is None else {"id": before.id, "version": before.version},
        "similarity": entry.extra["similarity"],
        "w0": entry.extra["w0"],
        "w_new": entry.extra["w_new"],
        "rounds": entry.extra["rounds"],
        "folded": entry.extra["folded"],
        "mg_city_success": last["mg_city"]["success_rate"],
        "new_city_success": last["new_city"]["success_rate"],
        "cl": asdict(cl),
        "wall_s": time.perf_counter() - t0,
        "run_dir": str(run_dir),
    }
