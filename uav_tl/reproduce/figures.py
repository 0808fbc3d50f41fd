"""The protocol's figures, drawn from its summary dict (see :mod:`uav_tl.reproduce.collect`).

:func:`make_figures` writes every figure of every experiment and returns, per section, the PNG
files written. Each figure also has its own function (same arguments: the summary, or one
experiment of it, and the output folder) that returns the paths it wrote and returns ``[]``
when the data it needs is absent:

* :func:`radio_maps`: the outage-probability maps of an experiment's cities;
* :func:`curves`: success rate and evaluation reward (or regret ratio) against training
  episodes, per strategy, mean over seeds with a min-max band;
* :func:`convergence_bars`: T_adapt per strategy, mean with a 95 % CI, the seeds as dots,
  runs that did not converge drawn at their budget;
* :func:`trajectories`: optimal, scratch and selected paths over a new city's outage map;
* :func:`similarity_heatmap`: similarity of each new city to each library city;
* :func:`mg_curves`: M_G and its continual-learning versions;
* :func:`cost`: CPU-hours per stage against the paper's 14 s/episode estimate.

Figures are 150 dpi PNGs (Agg backend); file names start with the experiment's name, e.g.
``paper_curves_york.png``. Reading a run's checkpoint (:func:`trajectories`) never writes into
its folder.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path
from typing import Any, Callable, Iterable, Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.patheffects as pe  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402
from scipy import stats  # noqa: E402

from uav_tl.agent import make_agent  # noqa: E402
from uav_tl.agent.config import learns_maps  # noqa: E402
from uav_tl.cities.catalog import CityConfig  # noqa: E402
from uav_tl.dataclass_dict import dataclass_from  # noqa: E402
from uav_tl.env import UAVWorld, move_spec  # noqa: E402
from uav_tl.env.baselines import OptimalPolicy  # noqa: E402
from uav_tl.env.planner import OptimalPlanner, evaluation_pairs  # noqa: E402
from uav_tl.figures import draw_overlay, draw_panel  # noqa: E402
from uav_tl.radio import RadioConfig, city_map_for  # noqa: E402
from uav_tl.reproduce.collect import PAPER_S_PER_EPISODE  # noqa: E402
from uav_tl.reproduce.tables import DERIVED, strategy_runs  # noqa: E402,F401
from uav_tl.training.checkpoint import CheckpointError, load_checkpoint  # noqa: E402
from uav_tl.training.evaluation import EvalConfig, greedy_rollout  # noqa: E402
from uav_tl.training.experiment import CHECKPOINT_FILE, CONFIG_FILE  # noqa: E402
from uav_tl.transfer import ExperimentConfig  # noqa: E402

DPI = 150
OFFSET_M = 4.0  # trajectories: shift of the model paths, metres (less than a 5 m cell)
SUCCESS_THRESHOLD = EvalConfig.success_threshold  # the convergence criterion's defaults
GAIN_THRESHOLD = EvalConfig.gain_threshold
SECTIONS = ("radio_maps", "curves", "convergence_bars", "trajectories", "similarity_heatmap", "mg_curves", "cost")

STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 8.5,
    "figure.titlesize": 12,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "savefig.dpi": DPI,
}
_FIXED_COLOURS = {
    "scratch": "#4d4d4d",
    "M_G": "#7b3294",
    "selection": "#d7191c",
    "naive": "#8c510a",
    "M_G^1": "#1b9e77",
    "M_G^2": "#e66101",
    "generalist": "#08306b",  # navy: the runs from the generalist (a model of several cities)
}
# no greys, purples, reds or browns: those are the fixed strategies' colours
_PALETTE = [
    "#1f78b4",
    "#33a02c",
    "#ff7f00",
    "#17becf",
    "#e7298a",
    "#bcbd22",
    "#a6cee3",
    "#b2df8a",
    "#fdbf6f",
    "#66c2a5",
    "#f781bf",
    "#999933",
]
BANDS = {"std": "mean +/- 1 std over seeds", "minmax": "min-max over seeds"}


# summary helpers -----------------------------------------------------------------------------
def _num(x) -> Optional[float]:
    """A finite float, or None (None, NaN, strings and the like)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _experiments(summary: dict) -> dict[str, dict]:
    return {k: v for k, v in ((summary or {}).get("experiments") or {}).items() if isinstance(v, dict)}


def _stages(exp: dict):
    """(city, stage) of every new city that has a stage, in deployment order."""
    for city in _new_cities(exp):
        stage = (exp.get("stages") or {}).get(city)
        if stage:
            yield city, stage


def _new_cities(exp: dict) -> list[str]:
    return list(exp.get("new_cities") or (exp.get("stages") or {}).keys())


def _selected_label(stage: dict) -> Optional[str]:
    decision = (stage or {}).get("decision") or {}
    if decision.get("fallback"):
        return "M_G"
    c = decision.get("chosen")
    return None if c is None else str(c)


def _colours(labels: Iterable[str]) -> dict[str, str]:
    out, i = {}, 0
    for lab in labels:
        if lab in _FIXED_COLOURS:
            out[lab] = _FIXED_COLOURS[lab]
        else:
            out[lab] = _PALETTE[i % len(_PALETTE)]
            i += 1
    return out


def _legend_label(label: str, stage: Optional[dict] = None) -> str:
    if label == "selection" and stage is not None:
        sel = _selected_label(stage)
        return f"selection (= {sel})" if sel else "selection"
    if label == "naive" and stage is not None:
        picks = sorted({str(v) for v in (stage.get("naive") or {}).values() if v is not None})
        return f"naive ({', '.join(picks)})" if picks else "naive"
    return label


def _save(fig, path: Path, pdf: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight", facecolor="white")
    if pdf:
        fig.savefig(path.with_suffix(".pdf"), bbox_inches="tight")
    plt.close(fig)
    return path


def _safe_name(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(s))


# curves --------------------------------------------------------------------------------------
def _run_series(run: dict, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """(episodes, values) of a run's curve for ``metric``, points with a missing value dropped."""
    xs, ys = [], []
    for p in run.get("curve") or []:
        if not isinstance(p, dict):
            continue
        x, y = _num(p.get("episodes")), _num(p.get(metric))
        if x is not None and y is not None:
            xs.append(x)
            ys.append(y)
    if not xs:
        return np.empty(0), np.empty(0)
    order = np.argsort(xs, kind="stable")
    return np.asarray(xs)[order], np.asarray(ys)[order]


def _band(
    runs: list[dict],
    metric: str,
    grid: np.ndarray,
    band: str = "std",
) -> Optional[tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """Mean and band (``std``: +/- 1 std; ``minmax``) over runs of ``metric`` interpolated onto
    ``grid``. A run is NaN before its first evaluation and holds its last value after its last
    (runs stopped early at convergence); the group ends where its longest run ends."""
    rows, end = [], -np.inf
    for r in runs:
        x, y = _run_series(r, metric)
        if len(x) == 0:
            continue
        v = np.interp(grid, x, y)
        v[grid < x[0]] = np.nan
        rows.append(v)
        end = max(end, float(x[-1]))
    if not rows:
        return None
    a = np.vstack(rows)
    a[:, grid > end + 1e-9] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(a, 0)
        if band == "minmax":
            lo, hi = np.nanmin(a, 0), np.nanmax(a, 0)
        else:
            sd = np.nanstd(a, 0, ddof=0)
            lo, hi = mean - sd, mean + sd
    return mean, lo, hi, len(rows)


def _has_metric(runs: Iterable[dict], metric: str) -> bool:
    return any(_num(p.get(metric)) is not None for r in runs for p in (r.get("curve") or []) if isinstance(p, dict))


def _plot_curve_panels(
    axes,
    groups: dict[str, list[dict]],
    metrics: list[tuple[str, str]],
    colours: dict[str, str],
    stage: Optional[dict] = None,
    emphasis: Iterable[str] = ("selection",),
    band: str = "std",
) -> None:
    ends = [x[-1] for rs in groups.values() for r in rs for x in [_run_series(r, "success_rate")[0]] if len(x)]
    starts = [x[0] for rs in groups.values() for r in rs for x in [_run_series(r, "success_rate")[0]] if len(x)]
    if not ends:
        return
    grid = np.linspace(min(starts), max(ends), 200)
    emphasis = set(emphasis)
    for ax, (metric, ylabel) in zip(axes, metrics):
        for label, runs in groups.items():
            b = _band(runs, metric, grid, band)
            if b is None:
                continue
            mean, lo, hi, n = b
            c = colours.get(label, "black")
            lw, z = (2.6, 4) if label in emphasis else (1.5, 3)
            ls = "--" if label == "naive" else "-"
            ax.plot(grid, mean, color=c, lw=lw, ls=ls, zorder=z, label=f"{_legend_label(label, stage)} (n={n})")
            if n > 1:
                if metric == "success_rate":
                    lo, hi = np.clip(lo, 0, 1), np.clip(hi, 0, 1)
                alpha = 0.16 if len(groups) <= 4 or label in emphasis else 0.08
                ax.fill_between(grid, lo, hi, color=c, alpha=alpha, lw=0, zorder=1)
        ax.set_xlabel("training episodes")
        ax.set_ylabel(ylabel)
        ax.set_xlim(grid[0], grid[-1])
        if metric == "success_rate":
            ax.axhline(SUCCESS_THRESHOLD, color="black", ls=":", lw=1.2, zorder=2)
            ax.text(
                grid[0],
                SUCCESS_THRESHOLD + 0.01,
                f" convergence threshold (success {SUCCESS_THRESHOLD:g})",
                fontsize=8,
                va="bottom",
                ha="left",
            )
            ax.set_ylim(-0.02, 1.05)
        elif metric == "gain_share":
            ax.axhline(GAIN_THRESHOLD, color="black", ls=":", lw=1.2, zorder=2)
            ax.text(
                grid[0],
                GAIN_THRESHOLD,
                f" convergence threshold (G {GAIN_THRESHOLD:g})",
                fontsize=8,
                va="bottom",
                ha="left",
            )


def _second_metric(runs: Iterable[dict]) -> tuple[str, str]:
    runs = list(runs)
    if _has_metric(runs, "gain_share"):
        return "gain_share", "G (share of the map's possible gain captured)"
    if _has_metric(runs, "reward"):
        return "reward", "mean evaluation return (reward summed per episode)"
    return "regret_ratio", "regret ratio (cost / optimal cost, reached pairs)"


def _curve_figure(
    groups: dict[str, list[dict]],
    title: str,
    path: Path,
    stage: Optional[dict] = None,
    colours: Optional[dict[str, str]] = None,
    pdf: bool = False,
    band: str = "std",
) -> list[Path]:
    groups = {k: v for k, v in groups.items() if any(len(_run_series(r, "success_rate")[0]) for r in v)}
    if not groups:
        return []
    colours = colours or _colours(groups)
    all_runs = [r for rs in groups.values() for r in rs]
    metrics = [("success_rate", "success rate (share of evaluation pairs reached)"), _second_metric(all_runs)]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(12.5, 4.6), layout="constrained")
        _plot_curve_panels(axes, groups, metrics, colours, stage, band=band)
        handles, labels = axes[0].get_legend_handles_labels()
        handles.append(Patch(color="grey", alpha=0.25))
        labels.append(f"band: {BANDS.get(band, band)}")
        fig.legend(handles, labels, loc="outside right center", frameon=False, title="strategy (mean over seeds)")
        fig.suptitle(
            f"{title}\ncurves interpolated onto a common episode grid; runs that stopped at convergence "
            "are held at their last value",
            fontsize=10.5,
        )
        return [_save(fig, path, pdf)]


def curves(exp: dict, out_dir: Path, name: str = "exp", pdf: bool = False, band: str = "std") -> list[Path]:
    """``<name>_curves_<city>.png`` for each new city: success rate and evaluation reward (else
    regret ratio) against training episodes, one line per strategy."""
    paths = []
    for city, stage in _stages(exp):
        groups = strategy_runs(stage)
        paths += _curve_figure(
            groups,
            f"{name}: learning curves in {city}",
            Path(out_dir) / f"{name}_curves_{_safe_name(city)}.png",
            stage,
            pdf=pdf,
            band=band,
        )
    return paths


# convergence bars ----------------------------------------------------------------------------
def _ci95(values: np.ndarray) -> float:
    n = len(values)
    if n < 2:
        return 0.0
    return float(stats.t.ppf(0.975, n - 1) * values.std(ddof=1) / math.sqrt(n))


def _budget(run: dict) -> Optional[float]:
    b = _num(run.get("budget"))
    if b is None:
        b = _num(run.get("episodes"))
    return b


def _t_values(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """T_adapt per run (the budget for runs that did not converge) and a mask of the converged."""
    vals, conv = [], []
    for r in runs:
        t = _num(r.get("t_adapt"))
        ok = t is not None and r.get("converged", True) is not False
        v = t if ok else _budget(r)
        if v is None:
            continue
        vals.append(v)
        conv.append(ok)
    return np.asarray(vals, dtype=float), np.asarray(conv, dtype=bool)


def convergence_bars(exp: dict, out_dir: Path, name: str = "exp", pdf: bool = False) -> list[Path]:
    """``<name>_convergence_<city>.png``: T_adapt per strategy, mean and 95 % CI over seeds."""
    paths = []
    for city, stage in _stages(exp):
        groups = {k: v for k, v in strategy_runs(stage).items() if len(_t_values(v)[0])}
        if not groups:
            continue
        colours = _colours(groups)
        sel = _selected_label(stage)
        with plt.rc_context(STYLE):
            fig, ax = plt.subplots(figsize=(max(6.5, 1.05 * len(groups) + 2.5), 4.8), layout="constrained")
            rng = np.random.default_rng(0)
            ticks, top = [], 0.0
            for i, (label, runs) in enumerate(groups.items()):
                vals, conv = _t_values(runs)
                mean, ci = float(vals.mean()), _ci95(vals)
                failed = int((~conv).sum())
                edge = "black"
                lw = 2.5 if label == "selection" else 0.8
                ax.bar(
                    i,
                    mean,
                    0.7,
                    color=colours[label],
                    alpha=0.85 if label == "selection" else 0.6,
                    edgecolor=edge,
                    linewidth=lw,
                    hatch="//" if failed else None,
                    zorder=2,
                )
                if ci > 0:
                    ax.errorbar(
                        i, mean, yerr=[[min(ci, mean)], [ci]], color="black", capsize=5, lw=1.3, zorder=4
                    )  # T_adapt >= 0: the interval is cut at 0
                jitter = rng.uniform(-0.18, 0.18, len(vals))
                ax.scatter(i + jitter[conv], vals[conv], s=22, color="black", zorder=5)
                ax.scatter(i + jitter[~conv], vals[~conv], s=40, marker="x", color="black", zorder=5)
                top = max(top, float(vals.max()), mean + ci)
                sel_lab = _selected_label(stage)
                tick = f"selection\n(= {sel_lab})" if label == "selection" and sel_lab else label
                tick += f"\n{failed}/{len(vals)} not conv." if failed else f"\nn={len(vals)}"
                ticks.append(tick)
            if "scratch" in groups:
                ax.axhline(
                    float(_t_values(groups["scratch"])[0].mean()),
                    color=_FIXED_COLOURS["scratch"],
                    ls="--",
                    lw=1,
                    zorder=1,
                )
            ax.set_xticks(range(len(groups)), ticks, rotation=0, fontsize=8)
            ax.set_ylabel("T_adapt (training episodes to converge)")
            picks = {str(k): v for k, v in (stage.get("naive") or {}).items() if v is not None}
            if "naive" in groups and picks:
                ax.set_xlabel(
                    "naive transfer's pick per seed: "
                    + ", ".join(f"{k}: {v}" for k, v in sorted(picks.items(), key=lambda kv: kv[0])),
                    fontsize=8,
                )
            ax.set_ylim(0, top * 1.12 if top > 0 else 1)
            ax.grid(axis="x", visible=False)
            legend = [
                Patch(facecolor="white", edgecolor="black", label="mean over seeds"),
                Line2D([], [], color="black", marker="|", ls="none", markersize=10, label="95 % CI (t)"),
                Line2D([], [], color="black", marker="o", ls="none", markersize=4, label="seed (converged)"),
                Line2D(
                    [],
                    [],
                    color="black",
                    marker="x",
                    ls="none",
                    markersize=6,
                    label="seed not converged (at its budget)",
                ),
                Patch(facecolor="white", edgecolor="black", hatch="//", label="bar includes non-converged runs"),
            ]
            if "scratch" in groups:
                legend.append(Line2D([], [], color=_FIXED_COLOURS["scratch"], ls="--", label="scratch mean"))
            ax.legend(handles=legend, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
            ax.set_title(
                f"{name}: episodes to converge in {city}"
                + (f" (selected source: {sel})" if sel else "")
                + "\nnon-converged runs counted at their episode budget (a lower bound)",
                fontsize=10.5,
            )
            paths.append(_save(fig, Path(out_dir) / f"{name}_convergence_{_safe_name(city)}.png", pdf))
    return paths


# radio maps ----------------------------------------------------------------------------------
_CITY_MAPS: dict[str, Any] = {}


def _run_config(run_dir) -> Optional[Any]:
    """The ExperimentConfig a run folder was made with (``config.json``, else the checkpoint's)."""
    if not run_dir:
        return None
    run_dir = Path(run_dir)
    data = None
    if (run_dir / CONFIG_FILE).is_file():
        try:
            data = json.loads((run_dir / CONFIG_FILE).read_text())
        except (OSError, ValueError):
            data = None
    if data is None and (run_dir / CHECKPOINT_FILE).is_file():
        try:
            data = load_checkpoint(run_dir / CHECKPOINT_FILE).get("config")
        except CheckpointError:
            data = None
    return dataclass_from(ExperimentConfig, data) if isinstance(data, dict) else None


def _city_map(city_cfg, radio_cfg=None, prior: str = "truth"):
    """The city's map as a run of it builds it, with the prior ``prior`` its policy observes."""
    radio_cfg = radio_cfg or RadioConfig()
    key = json.dumps([dataclasses.asdict(city_cfg), dataclasses.asdict(radio_cfg), prior], sort_keys=True, default=str)
    if key not in _CITY_MAPS:
        _CITY_MAPS[key] = city_map_for(city_cfg, radio_cfg, prior)
    return _CITY_MAPS[key]


def _all_runs(exp: dict) -> list[dict]:
    runs = list(exp.get("library_runs") or [])
    for stage in (exp.get("stages") or {}).values():
        runs += list((stage or {}).get("runs") or [])
    runs += list(((exp.get("cl") or {}).get("runs")) or [])
    return [r for r in runs if isinstance(r, dict)]


def city_map_of(name: str, exp: Optional[dict] = None):
    """A city's CityMap: built from the config of one of the experiment's runs in that city
    (the exact map it trained on), else the built-in city of that name with default radio."""
    for r in _all_runs(exp or {}):
        if r.get("city") == name and r.get("run_dir"):
            cfg = _run_config(r["run_dir"])
            if cfg is not None and cfg.city.name == name:
                return _city_map(cfg.city, cfg.radio)
    return _city_map(CityConfig(name=name, source="builtin"))


def _map_panel(ax, fig, cm, title: str) -> None:
    rm = cm.radio_map
    draw_panel(ax, fig, rm.psi, rm.extent, title, "magma_r", "psi = Pr(SINR <= 0 dB)", 0, 1)
    draw_overlay(ax, np.asarray(rm.stations), cm.launch_area, cm.target_area)
    if ax.get_legend() is not None:
        ax.get_legend().remove()


def _overlay_handles() -> list:
    return [
        Line2D(
            [],
            [],
            marker="^",
            ls="none",
            markerfacecolor="white",
            markeredgecolor="black",
            markersize=8,
            label="base station (O-DU)",
        ),
        Patch(fill=False, edgecolor="tab:green", ls="--", lw=2, label="launch area"),
        Patch(fill=False, edgecolor="tab:red", ls="--", lw=2, label="target area"),
    ]


def radio_maps(exp: dict, out_dir: Path, name: str = "exp", pdf: bool = False) -> list[Path]:
    """``<name>_radio_maps.png``: the outage-probability map of each city of the experiment
    (library, M_G's city, new cities), stations and launch/target areas drawn."""
    roles: dict[str, str] = {}
    for c in exp.get("library_cities") or []:
        roles.setdefault(c, "library")
    if exp.get("mg_city"):
        roles.setdefault(exp["mg_city"], "M_G's city")
    for c in _new_cities(exp):
        roles.setdefault(c, "new city")
    maps = []
    for city, role in roles.items():
        try:
            maps.append((city, role, city_map_of(city, exp)))
        except Exception as err:  # noqa: BLE001 - one missing city must not lose the others
            warnings.warn(f"radio map of {city!r} unavailable: {err}", stacklevel=2)
    if not maps:
        return []
    feats = exp.get("features") or {}
    ncol = min(4, len(maps))
    nrow = math.ceil(len(maps) / ncol)
    with plt.rc_context({**STYLE, "axes.grid": False}):
        fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, 4.3 * nrow), layout="constrained", squeeze=False)
        for ax, (city, role, cm) in zip(axes.flat, maps):
            rm = cm.radio_map
            f = feats.get(city) or {}
            alt = _num(f.get("uav_altitude")) or _num(rm.altitude)
            sub = (
                f"UAV at {alt:g} m, {len(rm.stations)} stations" if alt is not None else f"{len(rm.stations)} stations"
            )
            _map_panel(ax, fig, cm, f"{city} ({role})\n{sub}, {rm.provenance.channel_model}")
        for ax in list(axes.flat)[len(maps) :]:
            ax.set_visible(False)
        fig.legend(handles=_overlay_handles(), loc="outside lower center", ncol=3, frameon=False)
        fig.suptitle(
            f"{exp.get('title') or name}: outage probability at the UAV altitude "
            f"({maps[0][2].radio_map.provenance.frequency_hz / 1e6:g} MHz, 5 m grid)"
        )
        return [_save(fig, Path(out_dir) / f"{name}_radio_maps.png", pdf)]


# trajectories --------------------------------------------------------------------------------
def optimal_paths(
    planner, city_map, world_cfg, launches: np.ndarray, targets: np.ndarray
) -> list[Optional[np.ndarray]]:
    """The planner's optimal path from each launch to its target as positions ``[K + 1, 2]`` (the
    launch first, the cell within one step of the target last); None where the target is unreachable.

    The planner's greedy policy on its exact cost-to-go (:class:`~uav_tl.env.baselines.OptimalPolicy`:
    the move minimising ``1 + w_r psi(v) + cost_to_go(v)``, the Dijkstra recursion) flown through the
    world by the same rollout as the models, with no step limit short of the map's size. A list of
    ``Optional[np.ndarray]``."""
    policy = OptimalPolicy(planner, np.stack([planner.cost_to_go(t) for t in np.asarray(targets)]))
    unlimited = dataclasses.replace(world_cfg, max_steps=planner.geo.nx * planner.geo.ny)
    return [r["path"] if r["success"] else None for r in greedy_paths(policy, city_map, unlimited, launches, targets)]


def greedy_paths(actor, city_map, world_cfg, launches: np.ndarray, targets: np.ndarray) -> list[dict]:
    """Fly ``actor`` greedily for each launch/target pair (:func:`~uav_tl.training.evaluation.greedy_rollout`);
    returns per pair the positions flown ``[K + 1, 2]``, whether it reached the target or left the map,
    its steps and its cost sum(1 + w_r psi)."""
    env = UAVWorld(
        city_map.radio_map,
        world_cfg,
        city_map.launch_area,
        city_map.target_area,
        num_envs=len(launches),
        seed=0,
        prior_map=city_map.prior,
    )
    flown = greedy_rollout(env, actor, launches, targets, keep_path=True)
    return [
        {
            "path": path,
            "success": bool(flown["success"][i]),
            "left": bool(flown["left"][i]),
            "steps": int(flown["episode_steps"][i]),
            "cost": float(flown["cost"][i]),
        }
        for i, path in enumerate(flown["paths"])
    ]


def load_policy(run_dir, city_map=None):
    """(config, greedy actor) of a finished run, read from its ``checkpoint.pt`` without writing
    anything; the agent is built as :class:`~uav_tl.training.Experiment` builds it (a learner of
    the map, ``agent=mapping``, with the run's city map: ``city_map``, or made from its config)."""
    cfg = _run_config(run_dir)
    if cfg is None:
        raise FileNotFoundError(f"{run_dir} holds no readable config.json or checkpoint")
    state = load_checkpoint(Path(run_dir) / CHECKPOINT_FILE)
    maps = {}
    if learns_maps(cfg.agent.algorithm):
        cm = city_map or _city_map(cfg.city, cfg.radio, cfg.env.prior)
        maps = {"observed_map": cm.observed_map, "heights": cm.heights}
    agent = make_agent(cfg.agent, cfg.env, move_spec(), **maps)
    agent.load_state_dict({**state["agent"], "buffer": None})  # the networks; the replay buffer is not needed
    return cfg, agent.greedy_actor


def _pick_run(runs: list[dict], seed=None) -> Optional[dict]:
    ok = [r for r in runs if r.get("run_dir") and Path(r["run_dir"]).is_dir()]
    if not ok:
        return None
    if seed is not None:
        same = [r for r in ok if r.get("seed") == seed]
        if same:
            return same[0]
    return sorted(ok, key=lambda r: (r.get("seed") is None, r.get("seed") if isinstance(r.get("seed"), int) else 0))[0]


def trajectories(exp: dict, out_dir: Path, name: str = "exp", n_pairs: int = 2, pdf: bool = False) -> list[Path]:
    """``<name>_trajectories_<city>.png`` for each new city: the optimal path and the greedy
    paths of the scratch and the selected model (same seed where possible) for the first
    ``n_pairs`` launch/target pairs of the run's fixed evaluation set, over the outage map."""
    paths = []
    for city, stage in _stages(exp):
        groups = strategy_runs(stage)
        scratch = _pick_run(groups.get("scratch", []))
        selected = _pick_run(groups.get("selection", []), seed=scratch.get("seed") if scratch else None)
        models = [(lab, r) for lab, r in (("scratch", scratch), ("selection", selected)) if r is not None]
        if not models:
            continue
        try:
            cfg0 = _run_config(models[0][1]["run_dir"])
            cm = _city_map(cfg0.city, cfg0.radio, cfg0.env.prior)
        except Exception as err:  # noqa: BLE001
            warnings.warn(f"trajectories in {city!r}: cannot build the map ({err})", stacklevel=2)
            continue
        rm, world = cm.radio_map, cfg0.env
        launches, targets = evaluation_pairs(
            cm.launch_area,
            cm.target_area,
            max(cfg0.eval.n_pairs, n_pairs),
            cfg0.eval.seed,
            rm.origin,
            rm.cell_size,
            world.step_length,
        )
        launches, targets = launches[:n_pairs], targets[:n_pairs]
        planner = OptimalPlanner(rm, world.step_length, world.reward.w_r)
        opt_cost = planner.optimal_costs(launches, targets)
        optimal = optimal_paths(planner, cm, world, launches, targets)
        flown: dict[str, list[dict]] = {}
        names: dict[str, str] = {}
        for lab, run in models:
            try:
                _, actor = load_policy(run["run_dir"], cm)
                flown[lab] = greedy_paths(actor, cm, world, launches, targets)
                names[lab] = (
                    f"scratch (seed {run.get('seed')})"
                    if lab == "scratch"
                    else f"selected: {_selected_label(stage) or run.get('label')} (seed {run.get('seed')})"
                )
            except Exception as err:  # noqa: BLE001 - draw what can be drawn
                warnings.warn(
                    f"trajectories in {city!r}: cannot fly the {lab} model of {run.get('run_dir')}: {err}", stacklevel=2
                )
        # bright colours with a black outline read on every part of the magma map; the model
        # paths are shifted by +/- OFFSET_M so that shared segments stay visible side by side
        style = {
            "optimal": dict(color="white", ls="-", lw=3.0, shift=0.0),
            "scratch": dict(color="#4dff4d", ls=(0, (4, 2)), lw=2.0, shift=OFFSET_M),
            "selection": dict(color="#00e5ff", ls=(0, (6, 2, 1.5, 2)), lw=2.0, shift=-OFFSET_M),
        }
        with plt.rc_context({**STYLE, "axes.grid": False}):
            fig, axes = plt.subplots(1, n_pairs, figsize=(6.6 * n_pairs, 5.2), layout="constrained", squeeze=False)
            for k, ax in enumerate(axes.flat):
                _map_panel(ax, fig, cm, f"launch/target pair {k + 1}")
                stroke = [pe.Stroke(linewidth=4.2, foreground="black"), pe.Normal()]
                opt = optimal[k]
                handles = []
                if opt is not None:
                    st = style["optimal"]
                    (h,) = ax.plot(
                        opt[:, 0],
                        opt[:, 1],
                        color=st["color"],
                        ls=st["ls"],
                        lw=st["lw"],
                        path_effects=stroke,
                        zorder=6,
                        label=f"optimal (planner): {len(opt) - 1} steps, cost {opt_cost[k]:.1f}",
                    )
                    handles.append(h)
                for lab, res in flown.items():
                    r = res[k]
                    p = r["path"]
                    outcome = (
                        f"reached in {r['steps']} steps, cost {r['cost']:.1f} (regret {r['cost'] / opt_cost[k]:.2f})"
                        if r["success"]
                        else ("left the map" if r["left"] else f"not reached in {r['steps']} steps")
                    )
                    st = style[lab]
                    (h,) = ax.plot(
                        p[:, 0] + st["shift"],
                        p[:, 1] + st["shift"],
                        color=st["color"],
                        ls=st["ls"],
                        lw=st["lw"],
                        path_effects=stroke,
                        zorder=7,
                        label=f"{names[lab]}: {outcome}",
                    )
                    handles.append(h)
                    if not r["success"]:  # where the flight ended
                        e = rm.extent
                        ex = float(np.clip(p[-1, 0] + st["shift"], e[0], e[1]))
                        ey = float(np.clip(p[-1, 1] + st["shift"], e[2], e[3]))
                        ax.scatter(
                            ex,
                            ey,
                            marker="X",
                            s=90,
                            c=st["color"],
                            edgecolors="black",
                            linewidths=1.0,
                            zorder=8,
                            clip_on=False,
                        )
                ax.scatter(*launches[k], marker="o", s=110, c="white", edgecolors="black", linewidths=1.5, zorder=9)
                ax.scatter(*targets[k], marker="*", s=260, c="gold", edgecolors="black", linewidths=1.2, zorder=9)
                x0, x1, y0, y1 = rm.extent
                ax.set_xlim(x0, x1)
                ax.set_ylim(y0, y1)
                if any(not res[k]["success"] for res in flown.values()):
                    handles.append(
                        Line2D(
                            [],
                            [],
                            marker="X",
                            ls="none",
                            markerfacecolor="lightgrey",
                            markeredgecolor="black",
                            markersize=8,
                            label="end of a failed flight (off the map: at the edge)",
                        )
                    )
                handles += [
                    Line2D(
                        [],
                        [],
                        marker="o",
                        ls="none",
                        markerfacecolor="white",
                        markeredgecolor="black",
                        markersize=8,
                        label="launch",
                    ),
                    Line2D(
                        [],
                        [],
                        marker="*",
                        ls="none",
                        markerfacecolor="gold",
                        markeredgecolor="black",
                        markersize=12,
                        label="target",
                    ),
                ]
                ax.legend(
                    handles=handles,
                    loc="upper center",
                    bbox_to_anchor=(0.5, -0.13),
                    fontsize=7.5,
                    ncol=1,
                    frameon=False,
                )
            fig.suptitle(
                f"{name}: trajectories in {city} over the outage map\n(greedy policies; the first "
                f"{n_pairs} pairs of the fixed evaluation set, seed {cfg0.eval.seed}; model paths drawn "
                f"shifted by +/-{OFFSET_M:g} m so that overlaps stay visible)",
                fontsize=11,
            )
            paths.append(_save(fig, Path(out_dir) / f"{name}_trajectories_{_safe_name(city)}.png", pdf))
    return paths


# similarity ----------------------------------------------------------------------------------
def similarity_heatmap(exp: dict, out_dir: Path, name: str = "exp", pdf: bool = False) -> list[Path]:
    """``<name>_similarity.png``: similarity of each new city (rows) to each library city
    (columns), values written in the cells, the selected source outlined, tau in the title."""
    sim = exp.get("similarity") or {}
    rows, cols, matrix = list(sim.get("rows") or []), list(sim.get("cols") or []), sim.get("matrix") or []
    if not rows or not cols or not matrix:
        return []
    m = np.full((len(rows), len(cols)), np.nan)
    for i, row in enumerate(matrix[: len(rows)]):
        for j, v in enumerate((row or [])[: len(cols)]):
            x = _num(v)
            if x is not None:
                m[i, j] = x
    tau = _num(sim.get("tau"))
    selected = dict(sim.get("selected") or {})
    for r in rows:  # fall back on the stages' decisions
        if r not in selected:
            lab = _selected_label(((exp.get("stages") or {}).get(r)) or {})
            if lab:
                selected[r] = lab
    with plt.rc_context({**STYLE, "axes.grid": False}):
        fig, ax = plt.subplots(figsize=(1.25 * len(cols) + 3.2, 0.8 * len(rows) + 2.4), layout="constrained")
        cmap = plt.get_cmap("viridis").with_extremes(bad="#e6e6e6")
        im = ax.imshow(np.ma.masked_invalid(m), cmap=cmap, vmin=0, vmax=1, aspect="auto")
        fig.colorbar(im, ax=ax, label="similarity S(E_new, E_i)", shrink=0.9)
        for i in range(len(rows)):
            for j in range(len(cols)):
                v = m[i, j]
                if np.isnan(v):
                    ax.text(j, i, "n/a", ha="center", va="center", fontsize=8, color="#777777")
                else:
                    bold = tau is not None and v >= tau
                    ax.text(
                        j,
                        i,
                        f"{v:.2f}",
                        ha="center",
                        va="center",
                        fontsize=9.5,
                        fontweight="bold" if bold else "normal",
                        color="black" if v > 0.55 else "white",
                    )
            sel = selected.get(rows[i])
            if sel in cols:
                j = cols.index(sel)
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="#d7191c", lw=3, zorder=5))
        ylabels = [
            f"{r}\n-> {selected[r]}" + (" (fallback)" if selected.get(r) == "M_G" else "") if r in selected else r
            for r in rows
        ]
        ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
        ax.set_yticks(range(len(rows)), ylabels)
        ax.set_xlabel("library city (source model)")
        ax.set_ylabel("new city -> selected model")
        t = f"tau = {tau:g}" if tau is not None else "tau not given"
        ax.set_title(
            f"{name}: city similarity ({t}; bold: >= tau; red frame: selected source;\n"
            "n/a: city not in the library when the new city arrived)",
            fontsize=10,
        )
        return [_save(fig, Path(out_dir) / f"{name}_similarity.png", pdf)]


# M_G and continual learning ------------------------------------------------------------------
def _log_cities(version: dict, mg_city: Optional[str]) -> dict[str, tuple[str, str]]:
    """Keys of a CL log point that hold metrics -> (city, display name)."""
    keys: dict[str, tuple[str, str]] = {}
    folded = list(version.get("folded") or [])
    for point in version.get("log") or []:
        for k, v in (point or {}).items():
            if k == "round" or not isinstance(v, dict) or "success_rate" not in v or k in keys:
                continue
            city = {"mg_city": mg_city or "M_G's city", "new_city": folded[-1] if folded else "new city"}.get(k, k)
            if city == mg_city:
                keys[k] = (city, f"{city} (M_G's city)")
            elif folded and city == folded[-1]:
                keys[k] = (city, f"{city} (folded in by this version)")
            else:
                keys[k] = (city, city)
    return keys


def mg_curves(exp: dict, out_dir: Path, name: str = "exp", pdf: bool = False, band: str = "std") -> list[Path]:
    """``<name>_mg_cl_rounds.png``: success of M_G on each evaluated city across the CL rounds
    of each version; ``<name>_mg_curves_<target>.png``: success curves on the held-out city
    when fine-tuned from M_G, M_G^1, M_G^2 (mean over seeds, min-max band)."""
    cl = exp.get("cl")
    if not isinstance(cl, dict):
        return []
    paths = []
    versions = [v for v in (cl.get("versions") or []) if isinstance(v, dict) and v.get("log")]
    if versions:
        cities: list[str] = []
        for v in versions:
            cities += [c for c, _ in _log_cities(v, exp.get("mg_city")).values() if c not in cities]
        colours = _colours(cities)
        with plt.rc_context(STYLE):
            fig, axes = plt.subplots(
                1, len(versions), figsize=(5.2 * len(versions), 4.2), layout="constrained", squeeze=False, sharey=True
            )
            for ax, v in zip(axes.flat, versions):
                keys = _log_cities(v, exp.get("mg_city"))
                for k, (city, disp) in keys.items():
                    xs, ys = [], []
                    for p in v["log"]:
                        x, y = _num((p or {}).get("round")), _num(((p or {}).get(k) or {}).get("success_rate"))
                        if x is not None and y is not None:
                            xs.append(x)
                            ys.append(y)
                    if xs:
                        ax.plot(xs, ys, marker="o", ms=4, color=colours[city], label=disp)
                ax.axhline(SUCCESS_THRESHOLD, color="black", ls=":", lw=1, label=f"success {SUCCESS_THRESHOLD:g}")
                folded = ", ".join(v.get("folded") or []) or "none"
                ax.set_title(
                    f"{v.get('label', '?')} (version {v.get('version', '?')}; folded in: {folded})", fontsize=10
                )
                ax.set_xlabel("continual-learning round")
                ax.set_ylim(-0.02, 1.05)
                ax.legend(loc="lower right", frameon=False)
            axes.flat[0].set_ylabel("success rate of M_G (evaluation pairs reached)")
            fig.suptitle(f"{name}: M_G during continual learning (similarity-weighted federated averaging)")
            paths.append(_save(fig, Path(out_dir) / f"{name}_mg_cl_rounds.png", pdf))
    runs = [r for r in (cl.get("runs") or []) if isinstance(r, dict)]
    if runs:
        groups: dict[str, list[dict]] = {}
        for r in runs:
            groups.setdefault(str(r.get("label") or "?"), []).append(r)
        order = [v.get("label") for v in (cl.get("versions") or []) if isinstance(v, dict)]
        groups = {k: groups[k] for k in [*[o for o in order if o in groups], *sorted(set(groups) - set(order))]}
        target = cl.get("target") or runs[0].get("city") or "target"
        colours = _colours(groups)
        paths += _curve_figure(
            groups,
            f"{name}: fine-tuning in {target} (held out) from each version of M_G",
            Path(out_dir) / f"{name}_mg_curves_{_safe_name(target)}.png",
            colours=colours,
            pdf=pdf,
            band=band,
        )
    return paths


# cost ----------------------------------------------------------------------------------------
def _fmt_hours(v: float) -> str:
    if v >= 100:
        return f"{v:,.0f}"
    if v >= 10:
        return f"{v:.0f}"
    if v >= 1:
        return f"{v:.1f}"
    return f"{v:.2g}"


def cost(summary: dict, out_dir: Path, pdf: bool = False) -> list[Path]:
    """``cost.png``: CPU-hours per protocol stage next to the paper's estimate (episodes x
    14 s/episode on a laptop GPU), in hours on a log scale, with the totals."""
    c = (summary or {}).get("cost") or {}
    stages = [s for s in (c.get("stages") or []) if isinstance(s, dict)]
    if not stages:
        return []
    spe = _num(c.get("paper_s_per_episode")) or PAPER_S_PER_EPISODE
    labels = [f"{s.get('experiment', '')}\n{s.get('stage', '')}" for s in stages]
    ours = np.array([_num(s.get("cpu_hours")) or (_num(s.get("wall_s")) or 0.0) / 3600 for s in stages])
    eps = np.array([_num(s.get("episodes")) or 0.0 for s in stages])
    paper = eps * spe / 3600
    total_ours = _num(c.get("total_cpu_hours"))
    total_ours = float(ours.sum()) if total_ours is None else total_ours
    total_eps = _num(c.get("total_episodes"))
    total_eps = float(eps.sum()) if total_eps is None else total_eps
    total_paper = total_eps * spe / 3600
    x = np.arange(len(stages) + 1)
    ours_all, paper_all = np.append(ours, total_ours), np.append(paper, total_paper)
    positive = np.concatenate([ours_all[ours_all > 0], paper_all[paper_all > 0]])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(max(7.0, 0.95 * len(x) + 3), 4.8), layout="constrained")
        w = 0.38
        b1 = ax.bar(x - w / 2, ours_all, w, color="#1f78b4", label="this run: CPU-hours (measured)")
        b2 = ax.bar(
            x + w / 2,
            paper_all,
            w,
            color="#ff7f00",
            label=f"paper's estimate: episodes x {spe:g} s (laptop GPU), hours",
        )
        for bars, vals in ((b1, ours_all), (b2, paper_all)):
            for bar, v in zip(bars, vals):
                if v > 0:
                    ax.annotate(
                        _fmt_hours(v),
                        (bar.get_x() + bar.get_width() / 2, v),
                        ha="center",
                        va="bottom",
                        fontsize=7.5,
                        xytext=(0, 2),
                        textcoords="offset points",
                    )
        for bars in (b1, b2):
            bars[-1].set_edgecolor("black")
            bars[-1].set_linewidth(1.5)
        if len(positive) and positive.max() / max(positive.min(), 1e-12) > 20:
            ax.set_yscale("log")
            ax.set_ylim(positive.min() / 2, positive.max() * 3)
        ax.set_xticks(x, [*labels, "total"], fontsize=8)
        ax.set_ylabel("hours")
        ax.grid(axis="x", visible=False)
        ax.legend(loc="upper left", frameon=False)
        ratio = f"; {total_paper / total_ours:,.0f} x our CPU-hours" if total_paper > 0 and total_ours > 0 else ""
        ax.set_title(
            f"Wall-clock cost of the protocol: {total_ours:.3g} CPU-hours for {total_eps:,.0f} episodes\n"
            f"(paper's estimate for the same episodes: {total_paper:.3g} h{ratio})",
            fontsize=10.5,
        )
        return [_save(fig, Path(out_dir) / "cost.png", pdf)]


# everything ----------------------------------------------------------------------------------
def make_figures(
    summary: dict, out_dir: Path, strict: bool = False, pdf: bool = False, band: str = "std"
) -> dict[str, list[Path]]:
    """Every figure of every experiment of ``summary`` into ``out_dir``; returns section name ->
    PNG paths written (a section with nothing to draw maps to ``[]``). A figure that fails is
    reported by a warning and left out, unless ``strict``, which raises. ``pdf``: also write a
    PDF beside each PNG; ``band``: the seed band of the curves, ``std`` or ``minmax``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out: dict[str, list[Path]] = {s: [] for s in SECTIONS}
    per_exp: dict[str, Callable] = {
        "radio_maps": radio_maps,
        "curves": curves,
        "convergence_bars": convergence_bars,
        "trajectories": trajectories,
        "similarity_heatmap": similarity_heatmap,
        "mg_curves": mg_curves,
    }

    def attempt(section: str, fn: Callable, *args, **kw) -> None:
        try:
            out[section] += fn(*args, **kw)
        except Exception as err:  # noqa: BLE001 - one broken figure must not lose the report
            plt.close("all")
            if strict:
                raise
            warnings.warn(
                f"figure {section} ({kw.get('name', 'all')}) failed: {type(err).__name__}: {err}", stacklevel=2
            )

    for exp_name, exp in _experiments(summary).items():
        for section, fn in per_exp.items():
            kw = {"band": band} if section in ("curves", "mg_curves") else {}
            attempt(section, fn, exp, out_dir, name=_safe_name(exp_name), pdf=pdf, **kw)
    attempt("cost", cost, summary, out_dir, pdf=pdf)
    return out
