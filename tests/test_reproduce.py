"""The reproduction end to end on the smoke preset: every stage, table and figure; resuming
skips finished runs; bad presets, cities and mixed code versions are refused in one line."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import default_library_trace, poison_default_library

SECTIONS = [
    "## Setup",
    "### Method",
    "## Experiment `paper`",
    "## Experiment `real`",
    "### City features",
    "### Radio maps",
    "### Similarity matrix",
    "### Selection decisions",
    "### Convergence per strategy",
    "#### Learning curves",
    "### Improvement against scratch and naive transfer",
    "### Outage and regret of the final models",
    "### Selection regret",
    "### Trajectories",
    "### Continual learning of M_G",
    "### The generalist",
    "## Against the paper",
    "## Cost",
]
FIGURES = ["radio_maps", "curves", "convergence", "trajectories", "similarity", "mg", "cost"]


def reproduce(*args, timeout=1500, env=None):
    env = {**(env or os.environ), "WANDB_MODE": "offline", "WANDB_SILENT": "true"}
    return subprocess.run(
        [sys.executable, "-m", "uav_tl.reproduce", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def tables(text: str) -> list[list[list[str]]]:
    """Every Markdown table of the report as rows of cells (header and rule dropped)."""
    out, cur = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            cur.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif cur:
            out.append([row for row in cur[2:]])
            cur = []
    return out


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The smoke reproduction, run where the user-global model library is poisoned (and no
    $UAV_TL_LIBRARY): it keeps its libraries under its own output folder and never opens that one."""
    out = tmp_path_factory.mktemp("reproduce") / "smoke"
    poison = tmp_path_factory.mktemp("poisoned-default-library")
    env = {k: v for k, v in os.environ.items() if k != "UAV_TL_LIBRARY"} | poison_default_library(poison)
    before = default_library_trace(poison)
    r = reproduce("preset=smoke", f"out={out}", "tracker=csv", env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert default_library_trace(poison) == before, "the reproduction opened the user-global library"
    return out, r


@pytest.mark.slow
def test_smoke_report_has_every_section_with_numbers(smoke):
    out, r = smoke
    text = (out / "report.md").read_text()
    for section in SECTIONS:
        assert section in text, f"report lacks {section!r}"
    found = tables(text)
    assert len(found) >= 15, len(found)
    for table in found:
        assert table, "an empty table"
        for row in table:
            for cell in row[1:] if len(row) > 1 else row:
                if cell == "munich, etoile":  # the generalist's training cities
                    continue
                assert re.search(r"\d", cell), f"a table cell without a number: {cell!r} in {row}"
    # the setup names the preset, the seeds, the versions and the commit
    assert "smoke" in text and "torch 2.14.1" in text and "git commit" in text
    # every embedded figure exists, and each kind of figure is there
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    for img in images:
        assert (out / img).is_file() and (out / img).stat().st_size > 5000, img
    for kind in FIGURES:
        assert any(kind in Path(i).name for i in images), f"no {kind} figure in the report"
    assert (out / "report.html").read_text().count("<table>") == len(found)
    summary = json.loads((out / "summary.json").read_text())  # strict JSON (no NaN)
    paper = summary["experiments"]["paper"]
    assert [c for c in paper["stages"]] == ["york", "ottawa"]
    assert all(len(st["runs"]) == st["planned_runs"] for st in paper["stages"].values())
    assert "york" in paper["stages"]["ottawa"]["library"]  # york joined the library before ottawa
    assert [v["label"] for v in paper["cl"]["versions"]] == ["M_G", "M_G^1"]
    assert paper["cl"]["versions"][1]["folded"] == ["york"]
    progress = json.loads((out / "progress.json").read_text())
    assert progress["done"] == progress["total"] > 0


@pytest.mark.slow
def test_rerun_skips_finished_runs(smoke):
    """Running the command again runs only what has no results: here one run, as if killed
    before it finished (its checkpoint there, no results.json); every finished run is left alone."""
    out, _ = smoke
    results = sorted(out.glob("*/runs/*/results.json"))
    killed = next(p for p in results if "/runs/ottawa-scratch-s1-" in str(p))
    finished = {p: p.stat().st_mtime_ns for p in results if p != killed}
    killed.unlink()
    r = reproduce("preset=smoke", f"out={out}", "tracker=csv")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "paper/ottawa: 1 run(s) in" in r.stderr and r.stderr.count(" run(s) in ") == 1, r.stderr[-2000:]
    assert killed.exists()
    assert {p: p.stat().st_mtime_ns for p in finished} == finished


@pytest.mark.slow
def test_another_code_version_is_refused(smoke, tmp_path):
    out, _ = smoke
    copy = tmp_path / "copy"
    copy.mkdir()
    manifest = json.loads((out / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps({**manifest, "code_version": "0123456789abcdef"}))
    r = reproduce("preset=smoke", f"out={copy}", "tracker=csv")
    assert r.returncode != 0
    assert "another version of the training code" in r.stderr and "out=" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.slow
def test_unknown_preset_and_city_are_clear_errors(tmp_path):
    r = reproduce("preset=fast", f"out={tmp_path}")
    assert r.returncode != 0 and "preset" in r.stderr and "quick" in r.stderr  # Hydra lists the presets
    r = reproduce("preset=smoke", f"out={tmp_path}", "preset.experiments.paper.new_cities=[yrok]")
    assert r.returncode != 0
    assert "unknown city 'yrok'" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "paper").exists()


def test_decided_sources_run_only_what_selection_and_naive_picked(tmp_path):
    """preset.sources=decided: per seed, scratch, the selected model, that seed's naive draw and
    M_G; no other library model (the quick preset; the full matrix is benchmarks/transfer.py)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from uav_tl.reproduce.config import register
    from uav_tl.reproduce.protocol import CONF_DIR, ExperimentRun, Protocol, StagePlan

    register()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(
            config_name="reproduce",
            overrides=["preset=smoke", f"out={tmp_path}", "tracker=csv", "preset.sources=decided"],
        )
    rc = OmegaConf.to_object(cfg)
    protocol = Protocol(rc)
    er = ExperimentRun(protocol, "paper", rc.preset.experiments["paper"])
    sources = [
        {"city": c, "id": f"id-{c}", "converged": True} for c in ("birmingham", "manchester", "london", "rosslyn")
    ]
    plan = StagePlan(
        city="york",
        sources=sources,
        mg_id="id-mg",
        decision={"chosen": "manchester", "chosen_id": "id-manchester", "fallback": False},
        naive={"0": "london", "1": "manchester"},
    )
    got = sorted((s.seed, s.label) for s in er.stage_specs(plan))
    assert got == [
        (0, "M_G"),
        (0, "london"),
        (0, "manchester"),
        (0, "scratch"),
        (1, "M_G"),
        (1, "manchester"),
        (1, "scratch"),
    ]
    rc.preset.sources = "every"
    with pytest.raises(Exception, match="preset.sources='every' is not one of all, decided"):
        Protocol(rc)


def _protocol(tmp_path, *overrides):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from uav_tl.reproduce.config import register
    from uav_tl.reproduce.protocol import CONF_DIR, Protocol

    register()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="reproduce", overrides=["preset=smoke", f"out={tmp_path}", "tracker=csv", *overrides])
    return Protocol(OmegaConf.to_object(cfg))


def test_the_generalist_is_planned_beside_the_other_runs(tmp_path):
    """generalist: true adds one generalist per library seed to the library stage (the library and
    every other run unchanged) and, once it is registered, one run from it per seed and new city."""
    from uav_tl.reproduce.protocol import ExperimentRun, StagePlan

    off_p = _protocol(tmp_path, "preset.experiments.real.generalist=false")
    on_p = _protocol(tmp_path)  # the smoke preset's real experiment has it on
    off = ExperimentRun(off_p, "real", off_p.preset.experiments["real"])
    on = ExperimentRun(on_p, "real", on_p.preset.experiments["real"])
    assert on.library_path == off.library_path  # turning it on adds to the library there is
    assert [s.run_id for s in on.lib_specs] == [s.run_id for s in off.lib_specs]
    assert off.generalist_specs == [] and "generalist" not in off.planned()
    (gen,) = on.generalist_specs
    cfg = gen.config
    assert gen.label == "generalist" and gen.cities == ["munich", "etoile"]
    assert cfg["cities"] == ["munich", "etoile"] and cfg["library"]["register"] == "generalist"
    assert cfg["env"]["obs_mode"] == "crop" and cfg["agent"]["algorithm"] == "mapping"  # the twin task's generalist
    assert cfg["train"]["max_episodes"] == on_p.preset.generalist_episodes == 60
    assert cfg["library"]["path"] == str(on.library_path)
    assert on_p.planned_total() == off_p.planned_total() + 1 + 2  # the generalist, and one run per seed

    plan = StagePlan(
        city="florence",
        sources=[{"city": c, "id": f"id-{c}", "converged": True} for c in ("munich", "etoile")],
        mg_id="id-mg",
        decision={"chosen": "munich", "chosen_id": "id-munich", "fallback": False},
        naive={"0": "etoile", "1": "munich"},
    )
    # not registered yet: nothing to start from
    assert [s.run_id for s in on.stage_specs(plan)] == [s.run_id for s in off.stage_specs(plan)]
    run_dir = on.runs_dir / gen.run_id
    run_dir.mkdir(parents=True)
    (run_dir / "results.json").write_text(json.dumps({"library_entry": {"id": "id-gen", "kind": "generalist"}}))
    specs = on.stage_specs(plan)
    others = [s for s in specs if s.label != "generalist"]
    assert [s.run_id for s in others] == [s.run_id for s in off.stage_specs(plan)]
    runs = [s for s in specs if s.label == "generalist"]
    assert [(s.seed, s.strategy, s.source_id, s.register) for s in runs] == [
        (0, "generalist", "id-gen", "none"),
        (1, "generalist", "id-gen", "none"),
    ]
    c = runs[0].config
    assert c["city"]["name"] == "florence" and c["source_id"] == "id-gen" and c["cities"] == []
    # fine-tuned by the new city's own learner (the twin task's: the patch and its position)
    assert c["agent"]["algorithm"] == "mapping" and c["library"]["history"] is False
    assert c["train"]["max_episodes"] == on_p.preset.transfer_episodes


def test_the_generalist_row_is_left_out_when_it_did_not_run():
    from uav_tl.reproduce import tables as T

    run = {"seed": 0, "label": "scratch", "t_adapt": 10, "converged": True, "budget": 60, "episodes": 10, "final": {}}
    stage = {"library": ["munich"], "decision": {"chosen": "munich"}, "naive": {}, "runs": [run]}
    exp = {"stages": {"florence": stage}, "generalist": None}
    assert not T.has_generalist(exp) and "generalist" not in T.strategy_runs(stage)
    assert "generalist" not in T.convergence_table(stage)
    # on, but its runs are not there (yet): the row says so
    exp = {"stages": {"florence": {**stage, "generalist": {"train_cities": ["munich"], "planned_runs": 2}}}}
    assert T.has_generalist(exp) and "not run (0 of 2 runs)" in T.generalist_table(exp)
    gen = [dict(run, label="generalist", t_adapt=5, zero_shot_success=0.5, zero_shot_gain_share=0.1)]
    groups = T.strategy_runs({**stage, "runs": [run, *gen]})
    assert list(groups)[-1] == "generalist" and groups["generalist"] == gen


def test_the_generalist_zero_shot_interval_is_over_generalists_not_seeds():
    """Every seed that starts from the same generalist flies the same frozen policy on the same
    pairs before fine-tuning: one value, not a zero-width interval over the seeds."""
    from uav_tl.reproduce import tables as T

    def run(seed, source_id, g):
        return {"seed": seed, "label": "generalist", "source_id": source_id, "t_adapt": 5, "converged": True}, {
            "budget": 60,
            "episodes": 5,
            "final": {},
            "zero_shot_success": 0.9,
            "zero_shot_gain_share": g,
        }

    def row(runs):
        stage = {"library": ["munich"], "decision": {"chosen": "munich"}, "naive": {}, "runs": runs}
        stage["generalist"] = {"train_cities": ["munich"], "planned_runs": len(runs)}
        (line,) = [t for t in T.generalist_table({"stages": {"florence": stage}}).splitlines() if "florence" in t]
        return [c.strip() for c in line.strip("|").split("|")]

    same = row([{**a, **b} for a, b in (run(0, "g0", 0.2), run(1, "g0", 0.2), run(2, "g0", 0.2))])
    assert same[2] == "3 (1 generalist)" and same[4] == "0.200 (1 generalist)"
    two = row([{**a, **b} for a, b in (run(0, "g0", 0.1), run(1, "g1", 0.3), run(2, "g0", 0.1))])
    assert two[2] == "3 (2 generalists)" and two[4].startswith("0.200 [")


@pytest.mark.slow
def test_smoke_with_the_generalist_has_its_row(smoke):
    """The smoke preset's real experiment has the generalist on: it trains over the library cities,
    starts each seed's run in florence (held out) from it, and the report has its row with zero-shot
    success, G and T_adapt with CIs (resuming it is test_rerun_skips_finished_runs's)."""
    out, _ = smoke
    summary = json.loads((out / "summary.json").read_text())
    real = summary["experiments"]["real"]
    (trained,) = real["generalist"]["runs"]
    assert trained["cities"] == ["munich", "etoile"] and trained["library_entry"]["kind"] == "generalist"
    stage = real["stages"]["florence"]
    assert len(stage["runs"]) == stage["planned_runs"]
    runs = [r for r in stage["runs"] if r["label"] == "generalist"]
    assert sorted(r["seed"] for r in runs) == [0, 1]
    assert {r["source_id"] for r in runs} == {trained["library_entry"]["id"]}
    assert all(r["zero_shot_success"] is not None and r["zero_shot_gain_share"] is not None for r in runs)
    assert stage["generalist"]["held_out"] is True
    assert any(s["stage"] == "generalist" and s["runs"] == 1 for s in summary["cost"]["stages"])
    assert "generalist" not in summary["experiments"]["paper"] or not summary["experiments"]["paper"]["generalist"]
    text = (out / "report.md").read_text()
    assert "### The generalist" in text and "generalist 60 episodes" in text
    (row,) = [row for t in tables(text) for row in t if row[0] == "florence (held out)"]
    assert row[1] == "munich, etoile" and row[2] == "2 (1 generalist)"
    for cell in row[2:]:  # seeds, zero-shot success and G, T_adapt, the two reductions: numbers
        assert re.search(r"\d", cell) and "not run" not in cell, row
    assert any(row[0].startswith("generalist (fine-tuned") for t in tables(text) for row in t)
    assert any(row[0] == "florence: generalist" for t in tables(text) for row in t)
