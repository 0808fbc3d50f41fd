"""The report's tables (Markdown) and the statistics behind them.

T_adapt of a run that did not converge within its budget is counted at the budget (a lower
bound of its true T_adapt), and every table says how many runs that concerns. Spreads are the
sample standard deviation over seeds; 95 % confidence intervals of a mean use Student's t; the
CI of a relative reduction comes from a seed-paired bootstrap (2 000 resamples, fixed seed).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from scipy import stats

# the paper's published mean episodes to converge, from scratch and with the best transfer (docs/method.md §7.3)
PAPER_SCRATCH = {"york": 1380, "ottawa": 1340, "beijing": 1090}
PAPER_BEST_TRANSFER = {"york": 880, "ottawa": 750, "beijing": 590}
PAPER_REDUCTION = "44-56 %"
DERIVED = ("selection", "naive")  # strategies that are decisions over the runs, not runs of their own
# the runs from the generalist (a model of several cities, not a library city model): a strategy of
# its own, never one of the sources that selection, naive transfer and the selection regret rank
GENERALIST = "generalist"


# ------------------------------------------------------------------ statistics
def t_adapt(run: dict) -> float:
    return float(run["t_adapt"]) if run["converged"] and run["t_adapt"] is not None else float(run["budget"])


def describe(values: Sequence[float]) -> dict:
    x = np.asarray(values, dtype=np.float64)
    n = len(x)
    mean = float(x.mean()) if n else math.nan
    std = float(x.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else math.nan
    return {"n": n, "mean": mean, "std": std, "ci95": half, "lo": mean - half, "hi": mean + half}


def by_seed(runs: list[dict]) -> dict[int, float]:
    return {r["seed"]: t_adapt(r) for r in runs}


def paired_reduction(ours: list[dict], base: list[dict], n_boot: int = 2000) -> dict:
    """1 - mean(T_ours) / mean(T_base) over the seeds both have, with a paired bootstrap CI."""
    a, b = by_seed(ours), by_seed(base)
    seeds = sorted(set(a) & set(b))
    x, y = np.array([a[s] for s in seeds]), np.array([b[s] for s in seeds])
    if not seeds or y.mean() == 0:
        zero = bool(seeds) and x.mean() == 0
        return {
            "n": len(seeds),
            "reduction": 0.0 if zero else math.nan,
            "lo": 0.0 if zero else math.nan,
            "hi": 0.0 if zero else math.nan,
            "both_zero": zero,
        }
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(seeds), size=(n_boot, len(seeds)))
    ym = y[idx].mean(axis=1)
    boot = 1 - x[idx].mean(axis=1) / np.where(ym == 0, np.nan, ym)
    lo, hi = np.nanpercentile(boot, [2.5, 97.5])
    return {"n": len(seeds), "reduction": float(1 - x.mean() / y.mean()), "lo": float(lo), "hi": float(hi)}


def strategy_runs(stage: dict) -> dict[str, list[dict]]:
    """The runs of a new city's stage per strategy label, in plotting order.

    Labels: ``scratch``, each library source (in the order of ``stage["library"]``), any other
    label found (``M_G^1`` ...), ``M_G``, then the derived ``selection`` (the runs whose label
    is ``decision["chosen"]``, or ``M_G`` when ``decision["fallback"]``), ``naive`` (for
    seed s, the run labelled ``stage["naive"][str(s)]`` with seed s) and last ``generalist`` (the
    runs from the generalist). A label with no run is left out. Runs that already carry the label
    ``selection`` or ``naive`` are kept as they are.
    """
    stage = stage or {}
    runs = [r for r in (stage.get("runs") or []) if isinstance(r, dict)]
    by: dict[str, list[dict]] = {}
    for r in runs:
        by.setdefault(str(r.get("label") or r.get("strategy") or "?"), []).append(r)
    order = ["scratch", *[str(c) for c in (stage.get("library") or [])]]
    rest = sorted(k for k in by if k not in order and k not in ("M_G", *DERIVED, GENERALIST))
    out = {k: by[k] for k in [*order, *rest, "M_G"] if k in by}
    decision = stage.get("decision") or {}
    chosen = "M_G" if decision.get("fallback") else decision.get("chosen")
    if "selection" in by:
        out["selection"] = by["selection"]
    elif chosen is not None and str(chosen) in by:
        out["selection"] = list(by[str(chosen)])
    if "naive" in by:
        out["naive"] = by["naive"]
    else:
        picks = {str(k): str(v) for k, v in (stage.get("naive") or {}).items() if v is not None}
        naive = [r for r in runs if str(r.get("seed")) in picks and str(r.get("label")) == picks[str(r.get("seed"))]]
        if naive:
            out["naive"] = naive
    if GENERALIST in by:
        out[GENERALIST] = by[GENERALIST]
    return out


def outage_rate(point: dict) -> Optional[float]:
    steps = point.get("steps")
    return point["outage_count"] / steps if steps else None


# ------------------------------------------------------------------ formatting
def fmt(x: Optional[float], digits: int = 0) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "nan"
    return f"{x:,.{digits}f}"


def pct(x: Optional[float]) -> str:
    return "nan" if x is None or not math.isfinite(x) else f"{100 * x:+.0f} %"


def reduction(r: dict) -> str:
    """A paired reduction with its CI; "both 0" when neither needed an episode."""
    if r.get("both_zero"):
        return "±0 % (both 0 episodes)"
    return f"{pct(r['reduction'])} [{pct(r['lo'])}, {pct(r['hi'])}]"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def not_converged(runs: list[dict]) -> int:
    return sum(not r["converged"] for r in runs)


# ------------------------------------------------------------------ tables
def features_table(exp: dict) -> str:
    rows = []
    for city, f in exp["features"].items():
        role = "library" if city in exp["library_cities"] else "M_G's city" if city == exp["mg_city"] else "new"
        rows.append(
            [
                f"{city} ({role})",
                fmt(f["area_m2"] / 1e6, 3),
                fmt(100 * f["coverage"], 1),
                fmt(f["mean_height"], 1),
                fmt(f["max_height"], 1),
                fmt(f["n_stations"]),
                fmt(f["uav_altitude"]),
            ]
        )
    return markdown_table(
        [
            "city",
            "area (km²)",
            "building coverage (%)",
            "mean height (m)",
            "max height (m)",
            "stations",
            "UAV altitude (m)",
        ],
        rows,
    )


def similarity_table(exp: dict) -> str:
    s = exp["similarity"]
    rows = [
        [f"{r} (selected: {s['selected'].get(r, 'not yet')})", *(fmt(v, 3) for v in vals)]
        for r, vals in zip(s["rows"], s["matrix"])
    ]
    return markdown_table(["new city \\ city", *s["cols"]], rows)


def decisions_table(exp: dict) -> str:
    rows = []
    for city, st in exp["stages"].items():
        d = st["decision"]
        selectable = sum(1 for src in st["sources"] if src["converged"])
        fallback = " (fallback: best score below tau)" if d.get("fallback") else ""
        best = max(d["scores"].values()) if d.get("scores") else None
        rows.append(
            [
                f"{city} → {d['chosen']}{fallback}",
                fmt(best, 3) if best is not None else "no candidate (0)",
                fmt(d["tau"], 2),
                f"{selectable} of {len(st['sources'])}",
                ", ".join(f"{k} {v:.3f}" for k, v in d["scores"].items()) or "none of 0 converged",
            ]
        )
    return markdown_table(
        ["decision", "best similarity", "tau", "selectable models (converged)", "scores of the selectable models"], rows
    )


def convergence_table(stage: dict) -> str:
    rows = []
    chosen = stage["decision"]["chosen"]
    for label, runs in strategy_runs(stage).items():
        if not runs:
            continue
        d = describe([t_adapt(r) for r in runs])
        name = {
            "selection": f"selection (→ {chosen})",
            "naive": "naive (random library model)",
            GENERALIST: "generalist (fine-tuned; never trained here)",
        }.get(label, label)
        if label not in ("scratch", "selection", "naive", "M_G", GENERALIST):
            name = f"transfer from {label}"
        final = [r["final"].get("success_rate") for r in runs if r["final"].get("success_rate") is not None]
        rows.append(
            [
                name,
                f"{len(runs) - not_converged(runs)}/{len(runs)}",
                fmt(d["mean"]),
                fmt(d["std"]),
                f"[{fmt(d['lo'])}, {fmt(d['hi'])}]",
                fmt(float(np.mean([r["episodes"] for r in runs]))),
                fmt(float(np.mean(final)), 3) if final else "nan",
            ]
        )
    return markdown_table(
        ["strategy", "converged", "T_adapt mean (episodes)", "std", "95 % CI", "episodes flown", "final success"], rows
    )


def improvement_table(exp: dict) -> str:
    rows = []
    for city, st in exp["stages"].items():
        g = {"selection": [], "naive": [], "scratch": [], **strategy_runs(st)}
        sc, sel, nv = (describe([t_adapt(r) for r in g[k]])["mean"] for k in ("scratch", "selection", "naive"))
        vs_scratch, vs_naive = (
            paired_reduction(g["selection"], g["scratch"]),
            paired_reduction(g["selection"], g["naive"]),
        )
        paper = (
            (
                f"{100 * (1 - PAPER_BEST_TRANSFER[city] / PAPER_SCRATCH[city]):.0f} % "
                f"({PAPER_SCRATCH[city]} → {PAPER_BEST_TRANSFER[city]})"
            )
            if city in PAPER_SCRATCH
            else "not in the paper (0)"
        )
        rows.append([city, fmt(sc), fmt(sel), fmt(nv), reduction(vs_scratch), reduction(vs_naive), paper])
    return markdown_table(
        [
            "new city",
            "scratch T_adapt",
            "selection T_adapt",
            "naive T_adapt",
            "selection vs scratch: reduction [95 % CI]",
            "selection vs naive: reduction [95 % CI]",
            "paper: best transfer vs scratch",
        ],
        rows,
    )


def _mean_ci(values: list[float], digits: int = 3, unit: str = "seed") -> str:
    """A mean with its 95 % Student-t CI over ``unit``s (seeds), or "nan" without values."""
    if not values:
        return "nan"
    d = describe(values)
    ci = f" [{fmt(d['lo'], digits)}, {fmt(d['hi'], digits)}]" if d["n"] > 1 else f" (1 {unit})"
    return fmt(d["mean"], digits) + ci


def has_generalist(exp: dict) -> bool:
    """Whether the experiment ran the generalist (``generalist: true`` in its preset)."""
    return bool(exp.get("generalist")) or any(
        st.get("generalist") or any(r.get("label") == GENERALIST for r in st.get("runs") or [])
        for st in (exp.get("stages") or {}).values()
    )


def generalist_table(exp: dict) -> str:
    """Per new city, the runs from the generalist (a map-aware model trained over every library city
    at once, never in this one): its zero-shot success and G (the evaluation before any fine-tuning),
    its T_adapt when fine-tuned, and T_adapt against scratch and selection (seed-paired)."""
    rows = []
    for city, st in exp["stages"].items():
        g = {"scratch": [], "selection": [], GENERALIST: [], **strategy_runs(st)}
        runs, info = g[GENERALIST], st.get("generalist") or {}
        trained = ", ".join(info.get("train_cities") or []) or "the library cities"
        held = "held out" if info.get("held_out", True) else "NOT held out"
        if not runs:
            planned = info.get("planned_runs", 0)
            rows.append([f"{city} ({held})", trained, f"not run (0 of {planned} runs)", *["not run (0)"] * 5])
            continue
        d = describe([t_adapt(r) for r in runs])
        # the zero-shot is the frozen generalist on fixed pairs: the same for every run that starts
        # from the same generalist, so its interval is over the generalists, not the seeds
        first = {}
        for r in runs:
            if r.get("zero_shot_gain_share") is not None:
                first.setdefault(r.get("source_id") or r["seed"], r)
        zs = [r["zero_shot_success"] for r in first.values()]
        zg = [r["zero_shot_gain_share"] for r in first.values()]
        rows.append(
            [
                f"{city} ({held})",
                trained,
                f"{len(runs)} ({len(first)} generalist{'s' if len(first) != 1 else ''})",
                _mean_ci(zs, unit="generalist"),
                _mean_ci(zg, unit="generalist"),
                f"{fmt(d['mean'])} ± {fmt(d['ci95'])} ({len(runs) - not_converged(runs)}/{len(runs)} converged)",
                reduction(paired_reduction(runs, g["scratch"])),
                reduction(paired_reduction(runs, g["selection"])),
            ]
        )
    return markdown_table(
        [
            "new city",
            "generalist trained over",
            "seeds",
            "zero-shot success [95 % CI]",
            "zero-shot G [95 % CI]",
            "T_adapt fine-tuned (mean ± 95 % CI)",
            "generalist vs scratch: reduction [95 % CI]",
            "generalist vs selection: reduction [95 % CI]",
        ],
        rows,
    )


def generalist_training_table(exp: dict) -> str:
    """The generalist's training runs (one per library seed): convergence over all its cities at
    once, episodes flown, and its final success and G in each city."""
    gen = exp.get("generalist") or {}
    rows = []
    for r in sorted(gen.get("runs") or [], key=lambda r: r["seed"]):
        cities = (r.get("final") or {}).get("cities") or {}
        per_city = ", ".join(
            f"{c} {fmt(m.get('success_rate'), 2)} / {fmt(m.get('gain_share'), 2)}" for c, m in cities.items()
        )
        rows.append(
            [
                f"seed {r['seed']}",
                f"yes, at {fmt(r['t_adapt'])} episodes" if r["converged"] else f"no (budget {fmt(r['budget'])})",
                fmt(r["episodes"]),
                fmt(r["wall_s"] / 60, 1),
                per_city or "nan",
            ]
        )
    if not rows:
        rows.append([f"not run (0 of {gen.get('planned_runs', 0)} runs)", "nan", "nan", "nan", "nan"])
    return markdown_table(
        [
            "library seed",
            "converged in every city",
            "episodes flown",
            "wall (min)",
            "final success / G per training city",
        ],
        rows,
    )


def quality_table(exp: dict) -> str:
    """Final greedy evaluation of the models each strategy ends with (the best models)."""
    rows = []
    for city, st in exp["stages"].items():
        for label, runs in strategy_runs(st).items():
            if label not in ("scratch", "selection", "naive", "M_G", GENERALIST) or not runs:
                continue
            fin = [r["final"] for r in runs if r["final"]]
            succ = [f["success_rate"] for f in fin]
            gain = [f["gain_share"] for f in fin if f.get("gain_share") is not None]
            regret = [f["regret_ratio"] for f in fin if f.get("regret_ratio") is not None]
            outage = [o for f in fin if (o := outage_rate(f)) is not None]
            rows.append(
                [
                    f"{city}: {label}",
                    f"{len(runs)}",
                    fmt(float(np.mean(succ)), 3),
                    fmt(float(np.mean(gain)), 3) if gain else "nan",
                    fmt(float(np.mean(regret)), 3)
                    + (f" ({len(regret)} of {len(fin)} seeds)" if len(regret) < len(fin) else "")
                    if regret
                    else f"no target reached in {len(fin)} seeds",
                    fmt(100 * float(np.mean(outage)), 1) if outage else "nan",
                    fmt(float(np.mean([f["psi_sum"] for f in fin])), 2),
                ]
            )
    return markdown_table(
        [
            "new city: strategy",
            "seeds",
            "success rate",
            "G (share of the map's gain)",
            "regret ratio (cost / optimum)",
            "steps in outage (%)",
            "sum of psi per flight",
        ],
        rows,
    )


def selection_regret_table(exp: dict) -> str:
    rows = []
    for city, st in exp["stages"].items():
        g = {"selection": [], **strategy_runs(st)}
        sources = {k: v for k, v in g.items() if k not in ("scratch", *DERIVED, GENERALIST) and v}
        means = {k: describe([t_adapt(r) for r in v])["mean"] for k, v in sources.items()}
        best = min(means, key=means.get)
        chosen = st["decision"]["chosen"]
        a, b = by_seed(g["selection"]), by_seed(sources[best])
        diff = describe([a[s] - b[s] for s in sorted(set(a) & set(b))])
        rank = sorted(means.values()).index(means.get(chosen, math.inf)) + 1 if chosen in means else len(means)
        rows.append(
            [
                f"{city} → {chosen}",
                fmt(means.get(chosen)),
                f"{best} ({fmt(means[best])})",
                f"{fmt(diff['mean'])} ± {fmt(diff['ci95'])}",
                f"{rank} of {len(means)}",
            ]
        )
    return markdown_table(
        [
            "new city → selected",
            "T_adapt of the selected model",
            "best source in hindsight (T_adapt)",
            "selection regret (episodes, mean ± 95 % CI)",
            "rank of the selected model",
        ],
        rows,
    )


def continual_table(cl: dict) -> str:
    rows = []
    by_label: dict[str, list[dict]] = {}
    for r in cl["runs"]:
        by_label.setdefault(r["label"], []).append(r)
    for v in cl["versions"]:
        runs = by_label.get(v["label"], [])
        last = v["log"][-1] if v["log"] else {}
        own_success = (
            ", ".join(f"{k} {last[k]['success_rate']:.2f}" for k in last if k != "round")
            or "trained from scratch (0 CL rounds)"
        )
        d = describe([t_adapt(r) for r in runs]) if runs else None
        zs = [r["zero_shot_success"] for r in runs if r["zero_shot_success"] is not None]
        rows.append(
            [
                f"{v['label']} (v{v['version']}{', +' + ', +'.join(v['folded']) if v['folded'] else ''})",
                fmt(v["similarity"], 3) if v["similarity"] is not None else "1.000 (its own city)",
                fmt(v["w0"], 3) if v["w0"] is not None else "1.000",
                own_success,
                fmt(float(np.mean(zs)), 3) if zs else "nan",
                f"{fmt(d['mean'])} ± {fmt(d['ci95'])} ({len(runs) - not_converged(runs)}/{len(runs)} converged)"
                if d
                else "nan",
            ]
        )
    return markdown_table(
        [
            "version",
            "S_env of the city folded in",
            "w0",
            "success after the update (per city)",
            f"zero-shot success on {cl['target']}",
            f"T_adapt on {cl['target']} (mean ± 95 % CI)",
        ],
        rows,
    )


def censored_note(runs: list[dict]) -> str:
    """How many of these runs stopped at their budget unconverged (counted there: a lower bound
    of their T_adapt, so a reduction computed from them is an upper bound)."""
    n = not_converged(runs)
    return (
        (
            f" ({n} of {len(runs)} selection runs did not converge and count at their budget: the reduction is "
            f"an upper bound)"
        )
        if n
        else ""
    )


def paper_claims_table(summary: dict, experiment: str = "paper") -> str:
    exp = summary["experiments"].get(experiment)
    if not exp or not exp["stages"]:
        return markdown_table(
            ["claim", "paper", "ours", "verdict"], [["(the paper experiment did not run)", "0", "0", "0"]]
        )
    stages = exp["stages"]
    g = {c: {"selection": [], "naive": [], **strategy_runs(st)} for c, st in stages.items()}
    mean = {c: {k: describe([t_adapt(r) for r in v])["mean"] for k, v in gc.items() if v} for c, gc in g.items()}
    fewer = [c for c in stages if mean[c]["selection"] < mean[c]["scratch"]]
    red = {c: paired_reduction(g[c]["selection"], g[c]["scratch"]) for c in stages}
    red_n = {c: paired_reduction(g[c]["selection"], g[c]["naive"]) for c in stages}
    sources = {c: {k: v for k, v in g[c].items() if k not in ("scratch", *DERIVED, GENERALIST) and v} for c in stages}
    worse = [(c, k) for c in stages for k in sources[c] if mean[c][k] > mean[c]["scratch"]]
    # a source that never converged within a budget below scratch's T_adapt: its T_adapt is unknown
    undecided = [
        (c, k)
        for c in stages
        for k, v in sources[c].items()
        if (c, k) not in worse and not_converged(v) == len(v) and mean[c][k] <= mean[c]["scratch"]
    ]
    all_sources = (summary.get("preset") or {}).get("sources", "all") == "all"  # else claim 4 is not measured
    censored = censored_note([r for c in stages for r in g[c]["selection"]])
    claim4 = ["4. a dissimilar source can be worse than scratch", "1 case named (Rosslyn)"]
    n_pairs = sum(len(v) - 3 - (GENERALIST in v) for v in mean.values())  # scratch, selection, naive
    rows = [
        [
            "1. selection needs fewer episodes than scratch in every new city",
            f"{len(PAPER_SCRATCH)}/{len(PAPER_SCRATCH)} cities",
            "; ".join(f"{c} {fmt(mean[c]['selection'])} vs {fmt(mean[c]['scratch'])}" for c in stages),
            f"{'holds' if len(fewer) == len(stages) else 'differs'}: {len(fewer)}/{len(stages)} cities" + censored,
        ],
        [
            "2. reduction of T_adapt against scratch",
            PAPER_REDUCTION,
            "; ".join(f"{c} {reduction(red[c])}" for c in stages),
            f"{sum(0.44 <= red[c]['reduction'] <= 0.56 for c in stages)}/{len(stages)} cities inside 44-56 %, "
            f"{sum(red[c]['reduction'] > 0.56 for c in stages)} above, "
            f"{sum(red[c]['reduction'] < 0.44 for c in stages)} below" + censored,
        ],
        [
            "3. selection against naive transfer",
            "up to 40 % fewer episodes",
            "; ".join(f"{c} {reduction(red_n[c])}" for c in stages),
            f"selection better in {sum(red_n[c]['reduction'] > 0 for c in stages)}/{len(stages)} cities, equal in "
            f"{sum(red_n[c]['reduction'] == 0 for c in stages)}, "
            f"worse in {sum(red_n[c]['reduction'] < 0 for c in stages)}",
        ],
        [
            *claim4,
            "only the sources selection and naive transfer picked were run (preset.sources=decided); "
            "`python benchmarks/transfer.py --matrix` runs every source on every city",
            "not measured by this preset",
        ]
        if not all_sources
        else [
            *claim4,
            "; ".join(f"{k} in {c} ({fmt(mean[c][k])} vs {fmt(mean[c]['scratch'])})" for c, k in worse)
            or f"no source slower than scratch (0 of {n_pairs} source-city pairs)",
            f"{'holds' if worse else 'not seen'}: {len(worse)} source-city pair(s)"
            + (
                f"; {len(undecided)} undecided ({', '.join(f'{k} in {c}' for c, k in undecided)}: "
                f"no convergence within the transfer budget, below scratch's T_adapt)"
                if undecided
                else ""
            ),
        ],
    ]
    cl = exp.get("cl")
    if cl and cl["runs"]:
        by = {}
        for r in cl["runs"]:
            by.setdefault(r["label"], []).append(r)
        last = cl["versions"][-1]["label"]
        m0, m1 = (describe([t_adapt(r) for r in by.get(k, [])])["mean"] for k in ("M_G", last))
        z0, z1 = (
            float(
                np.mean(
                    [r["zero_shot_success"] for r in by.get(k, []) if r["zero_shot_success"] is not None] or [math.nan]
                )
            )
            for k in ("M_G", last)
        )
        red5 = paired_reduction(by.get(last, []), by.get("M_G", []))
        ci5 = f"seed-paired 95 % CI [{pct(red5['lo'])}, {pct(red5['hi'])}]"
        verdict = (
            (
                f"holds: {100 * (1 - m1 / m0):.0f} % fewer episodes, {ci5}"
                if red5["lo"] > 0
                else f"not shown at these seeds: {100 * (1 - m1 / m0):.0f} % fewer episodes on average, but the {ci5} "
                f"includes 0"
            )
            if m1 < m0
            else f"holds on zero-shot success only (+{z1 - z0:.3f}; T_adapt {fmt(m1)} both)"
            if m1 == m0 and z1 > z0
            else f"not seen: T_adapt {fmt(m0)} → {fmt(m1)}"
        )
        rows.append(
            [
                f"5. CL-updated M_G improves over the original M_G (on {cl['target']})",
                "M_G^2 better than M_G (no number published)",
                f"T_adapt {fmt(m0)} → {fmt(m1)}; zero-shot success {fmt(z0, 3)} → {fmt(z1, 3)} ({last})",
                verdict,
            ]
        )
    else:
        rows.append(
            [
                "5. CL-updated M_G improves over the original M_G",
                "M_G^2 better than M_G",
                "CL did not run (0)",
                "not measured (0)",
            ]
        )
    return markdown_table(["claim", "paper", "ours", "verdict"], rows)


def cost_table(cost: dict) -> str:
    rows = [
        [
            f"{s['experiment']}/{s['stage']}",
            str(s["runs"]),
            fmt(s["episodes"]),
            fmt(s["cpu_hours"], 3),
            fmt(s["episodes"] * cost["paper_s_per_episode"] / 3600, 2),
        ]
        for s in cost["stages"]
    ]
    if cost["cl_updates"]:
        rows.append(
            [
                "CL updates of M_G",
                str(cost["cl_updates"]),
                f"{fmt(cost['cl_episodes'])} (both clients)",
                fmt(cost["cl_update_wall_s"] / 3600, 3),
                fmt(cost["cl_episodes"] * cost["paper_s_per_episode"] / 3600, 2),
            ]
        )
    rows.append(
        [
            "total",
            str(sum(s["runs"] for s in cost["stages"])),
            fmt(cost["total_episodes"]),
            fmt(cost["total_cpu_hours"], 3),
            fmt(cost["paper_estimate_hours"], 2),
        ]
    )
    return markdown_table(
        [
            "stage",
            "runs",
            "episodes",
            "CPU-hours (ours, 1 core per run)",
            f"hours at the paper's {cost['paper_s_per_episode']:g} s/episode",
        ],
        rows,
    )
