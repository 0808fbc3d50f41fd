"""The protocol's report: ``summary.json``, ``report.md`` and ``report.html`` (figures embedded),
with the preset, seeds, versions and commit it came from."""

from __future__ import annotations

import json
import time
from pathlib import Path

from uav_tl.atomic import write_text
from uav_tl.reproduce import tables as T
from uav_tl.reproduce.collect import collect
from uav_tl.reproduce.figures import make_figures
from uav_tl.reproduce.protocol import Protocol, git_commit

METHOD_NOTES = """\
* **T_adapt** is the number of training episodes until the greedy policy reaches >= 95 % success
  and captures G >= 0.5 of the gain the radio map makes possible (G = (C_blind - C) / (C_blind -
  C_opt) per evaluation pair, C_blind the mean cost of a random fewest-steps path, a failed pair
  -1), at every evaluation over 150 episodes (0: the transferred model meets it before any
  fine-tuning). No map-blind policy meets this criterion in any city (`python
  benchmarks/map_blind.py`). A run that does not converge within its budget (scratch
  {scratch} episodes, transfer {transfer}) is counted at the budget, a lower bound, and the
  "converged" column says how many did.
* **Selection and naive transfer are decisions**, taken with the library code
  (`+strategy=selection`, and `+strategy=naive strategy.naive_pick=random strategy.selectable=all`
  per seed) against the library as it stood when the city arrived. A run's training depends only
  on its start model, city, seed and config, so "selection, seed s" is the run from the selected
  model with seed s, and "naive, seed s" the run from the model naive transfer drew for seed s.
  Selection considers only library models that converged in their own city
  (`strategy.selectable=converged`); naive draws from all of them.
* **Statistics**: mean and sample standard deviation over seeds; 95 % confidence intervals of
  means from Student's t; reductions with a seed-paired bootstrap (2 000 resamples).
* **The cities** are statistical twins of the paper's (same feature table, procedural streets)
  on maps ray-traced with Sionna RT; the paper's own maps were made with a commercial ray
  tracer and are not public, so absolute episode counts are not expected to match.
"""


def _figures(summary: dict, out: Path) -> dict[str, list[Path]]:
    return make_figures(summary, out / "figures")


def _embed(paths: list[Path], root: Path, prefix: str | None = None) -> str:
    chosen = [p for p in paths if prefix is None or Path(p).name.startswith(prefix)]
    return "\n\n".join(f"![{Path(p).stem}]({Path(p).relative_to(root).as_posix()})" for p in chosen)


def _generalist_section(e: dict, pre: dict) -> list[str]:
    gen = e.get("generalist") or {}
    cities = ", ".join(gen.get("train_cities") or e["library_cities"])
    network = gen.get("network") or "vin"
    if network == "twin_correction":  # the twin task's generalist: the mapping learner over several cities
        what = (
            f"One mapping learner trained over every library city at once ({cities}; "
            "`+strategy=scratch +experiment=generalist`, the crop observation `env=twin_crop`, at most "
            f"{pre.get('generalist_episodes', 'nan')} episodes, one per library seed): one measured map per city "
            "and **one** model of where the prior errs, refitted on every city's measurements. Then started in "
            "each new city, which it never flew: **zero-shot** is a fresh learner of that city with the "
            "generalist's model and nothing measured, before any fine-tuning; then it is fine-tuned with the "
            f"transfer budget ({pre['transfer_episodes']} episodes; `+strategy=generalist source_id=<its id>`). "
            "Its model is of the library models' kind (`twin_correction`), fitted on several cities' "
            "measurements instead of one; it is never one of the sources selection and naive transfer pick "
            "from, nor of the selection regret's."
        )
    else:
        what = (
            f"One map-aware policy (observation `env=crop`, network `agent={network}`) trained over every library "
            f"city at once ({cities}; `+strategy=scratch +experiment=generalist_oracle`, at most "
            f"{pre.get('generalist_episodes', 'nan')} episodes, one per library seed), then started in each new "
            "city, which it never trained in: **zero-shot** is its greedy evaluation there before any "
            f"fine-tuning, then it is fine-tuned with the transfer budget ({pre['transfer_episodes']} episodes; "
            "`+strategy=generalist source_id=<its id>`). Its network is not the library models' (the crop and "
            f"`{network}` against the 5 x 5 patch and the MLP), so this compares strategies, not weights; it is "
            "never one of the sources selection and naive transfer pick from, nor of the selection regret's."
        )
    return [
        "### The generalist",
        "",
        what,
        "",
        T.generalist_training_table(e),
        "",
        T.generalist_table(e),
        "",
    ]


def render(summary: dict, figures: dict[str, list[Path]], out: Path) -> str:
    pre, code, cost = summary["preset"], summary["code"], summary["cost"]
    seeds = {name: e["seeds"] for name, e in summary["experiments"].items()}
    v = code["versions"]
    md = [
        f"# uav-tl: the paper's protocol, `{pre['name']}` preset",
        "",
        f"Written {time.strftime('%Y-%m-%d %H:%M:%S %Z')} from the runs in `{summary['out']}`.",
        "",
        "## Setup",
        "",
        *(
            f"- **{k}**: {val}"
            for k, val in [
                ("command", f"`{summary['command']}`"),
                (
                    "preset",
                    f"{pre['name']} (budgets: scratch {pre['scratch_episodes']}, transfer {pre['transfer_episodes']} "
                    + (
                        f"episodes, generalist {pre.get('generalist_episodes')} "
                        if any(T.has_generalist(e) for e in summary["experiments"].values())
                        else ""
                    )
                    + f"episodes; CL {pre['cl']['rounds']} rounds; sources: {pre.get('sources', 'all')})",
                ),
                (
                    "seeds",
                    "; ".join(f"{k}: {', '.join(map(str, s))}" for k, s in seeds.items())
                    + f"; library models: {', '.join(map(str, pre['library_seeds']))}",
                ),
                ("git commit", f"{code['commit']} (when the protocol started); {git_commit()} (this report)"),
                ("training-code version (hash)", code["code_version"]),
                ("versions", ", ".join(f"{k} {val}" for k, val in v.items() if k not in ("platform",))),
                ("platform", v.get("platform", "")),
                (
                    "logger of the runs launched by this invocation",
                    f"{code['logger']}"
                    + (f" (wandb group `{code['wandb_group']}`)" if code.get("wandb_group") else ""),
                ),
                ("failed runs", f"{len(summary['failed_runs'])} " + ", ".join(summary["failed_runs"][:5])),
            ]
        ),
        "",
        "### Method",
        "",
        METHOD_NOTES.format(scratch=pre["scratch_episodes"], transfer=pre["transfer_episodes"]),
        "",
    ]
    for name, e in summary["experiments"].items():
        md += [
            f"## Experiment `{name}`: {e['title']}",
            "",
            f"Library {', '.join(e['library_cities'])}; M_G trained in `{e['mg_city']}`; new cities in order "
            f"{', '.join(e['new_cities'])}; seeds {', '.join(map(str, e['seeds']))}.",
            "",
            "### City features",
            "",
            T.features_table(e),
            "",
            "### Radio maps",
            "",
            _embed(figures.get("radio_maps", []), out, f"{name}_"),
            "",
            "### Similarity matrix",
            "",
            f"S(new city, city) with weights {e['similarity']['weights']}, normalised over "
            f"{e['similarity']['normalised_over']} (the selection itself normalises over the library it saw).",
            "",
            T.similarity_table(e),
            "",
            _embed(figures.get("similarity_heatmap", []), out, f"{name}_"),
            "",
            "### Selection decisions",
            "",
            T.decisions_table(e),
            "",
        ]
        if e["stages"]:
            md += ["### Convergence per strategy", ""]
            for city, st in e["stages"].items():
                md += [f"**{city}** ({len(st['runs'])} of {st['planned_runs']} runs)", "", T.convergence_table(st), ""]
            md += [
                _embed(figures.get("convergence_bars", []), out, f"{name}_"),
                "",
                "#### Learning curves",
                "",
                _embed(figures.get("curves", []), out, f"{name}_"),
                "",
                "### Improvement against scratch and naive transfer",
                "",
                T.improvement_table(e),
                "",
                *(_generalist_section(e, pre) if T.has_generalist(e) else []),
                "### Outage and regret of the final models",
                "",
                T.quality_table(e),
                "",
                "### Selection regret",
                "",
                "T_adapt of the selected model minus that of the best source in hindsight (the source with "
                "the lowest mean T_adapt, M_G included), seed by seed"
                + (
                    " (among the sources this preset ran: selection's and naive transfer's picks and M_G, "
                    "preset.sources=decided)"
                    if pre.get("sources") == "decided"
                    else ""
                )
                + ".",
                "",
                T.selection_regret_table(e),
                "",
                "### Trajectories",
                "",
                _embed(figures.get("trajectories", []), out, f"{name}_"),
                "",
            ]
        if e.get("cl"):
            cl = e["cl"]
            md += [
                "### Continual learning of M_G",
                "",
                f"M_G folded with {', '.join(e['new_cities'][:-1])} in turn ({cl['rounds']} rounds, "
                f"{cl['weighting']} weighting), each version fine-tuned on {cl['target']} over the seeds "
                f"(M_G's row reuses the {cl['target']} stage's M_G runs).",
                "",
                T.continual_table(cl),
                "",
                _embed(figures.get("mg_curves", []), out, f"{name}_"),
                "",
            ]
    md += [
        "## Against the paper",
        "",
        "The paper's qualitative claims (docs/method.md §7.3), checked on the `paper` experiment.",
        "",
        T.paper_claims_table(summary),
        "",
        "## Cost",
        "",
        f"Total {cost['total_cpu_hours']:.3f} CPU-hours for {cost['total_episodes']:,} training episodes "
        f"({cost['protocol_wall_s'] / 60:.1f} min of wall time over all invocations, "
        f"{summary['preset'].get('jobs', 'several')} runs at a time). At the paper's estimate of "
        f"{cost['paper_s_per_episode']:g} s per episode on a laptop GPU the same episodes would take "
        f"{cost['paper_estimate_hours']:.1f} hours; ours cost "
        f"{3600 * cost['total_cpu_hours'] / max(cost['total_episodes'], 1):.4f} CPU-seconds per episode "
        f"(batched environment, {summary['preset'].get('jobs', 1)} runs side by side, 1 thread each).",
        "",
        T.cost_table(cost),
        "",
        _embed(figures.get("cost", []), out),
        "",
    ]
    return "\n".join(md)


def write_report(protocol: Protocol) -> Path:
    out = protocol.out
    summary = collect(protocol)
    summary["preset"]["jobs"] = protocol.cfg.jobs
    write_text(out / "summary.json", json.dumps(summary, indent=1))
    figures = _figures(summary, out)
    text = render(summary, figures, out)
    write_text(out / "report.md", text)
    try:
        import markdown

        body = markdown.markdown(text, extensions=["tables"])
        write_text(
            out / "report.html",
            "<!doctype html><meta charset='utf-8'><title>uav-tl report</title>"
            "<style>body{font-family:sans-serif;max-width:70em;margin:auto}table{border-collapse:collapse}"
            "td,th{border:1px solid #bbb;padding:2px 6px}img{max-width:100%}</style>\n" + body,
        )
    except ImportError:
        pass
    return out / "report.md"
