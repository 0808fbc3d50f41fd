"""benchmarks/generalist.py skips finished runs: it must not report runs of other settings as its own."""

import json
import shutil
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from uav_tl.config import compose_experiment
from uav_tl.training.experiment import CONFIG_FILE

ROOT = Path(__file__).resolve().parents[1]
OSM = ROOT / "uav_tl" / "data" / "osm" / "munich-small.osm"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import generalist

        yield generalist
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


def finished(run_dir: Path, overrides: list[str]) -> Path:
    run_dir.mkdir(parents=True)
    (run_dir / CONFIG_FILE).write_text(json.dumps(asdict(compose_experiment(overrides))))
    (run_dir / "results.json").write_text("{}")
    return run_dir


def test_a_finished_run_of_other_settings_is_refused_in_one_line(bench, tmp_path):
    base = ["+strategy=scratch", "city=york", "seed=1", "train.max_episodes=6000"]
    run = finished(tmp_path / "scratch" / "york-seed1", base)
    assert bench.finished_elsewise([(base, run, tmp_path / "log")]) is None
    assert bench.finished_elsewise([(base + ["agent.compile_loss=inductor"], run, tmp_path / "log")]) is None
    msg = bench.finished_elsewise([(base + ["agent.lr=0.001"], run, tmp_path / "log")])
    assert "agent.lr" in msg and "use another --out" in msg and "\n" not in msg
    budget = bench.finished_elsewise([(base[:-1] + ["train.max_episodes=200"], run, tmp_path / "log")])
    assert "train.max_episodes: 6000 -> 200" in budget
    # the crop's settings do not act on a patch run: a coarse-view benchmark reuses it
    assert bench.finished_elsewise([(base + ["env.crop_coarse_m=80"], run, tmp_path / "log")]) is None
    crop = ["+strategy=scratch", "city=york", "env=crop", "agent=cnn"]
    crop_run = finished(tmp_path / "scratch_crop" / "york-seed0", crop)
    assert "env.crop_coarse_m" in bench.finished_elsewise([(crop + ["env.crop_coarse_m=80"], crop_run, tmp_path)])


def test_the_same_osm_extract_from_another_checkout_is_the_same_city(bench, tmp_path):
    moved = tmp_path / "elsewhere" / OSM.name
    moved.parent.mkdir()
    shutil.copy(OSM, moved)
    here = ["+strategy=scratch", "city=osm", f"city.osm_file={OSM}"]
    run = finished(tmp_path / "scratch" / "munich_small-seed0", here)
    there = ["+strategy=scratch", "city=osm", f"city.osm_file={moved}"]
    assert bench.finished_elsewise([(there, run, tmp_path / "log")]) is None
    moved.write_text(moved.read_text().replace("building", "buildinq", 1))
    assert "city.osm_file" in bench.finished_elsewise([(there, run, tmp_path / "log")])


def test_the_crop_planner_reference_plans_on_the_generalists_crop(bench):
    """The benchmark's map-aware reference: the crop planner on the crop the generalist observes
    (without its coarse view), none where the crop's points are not one move apart."""
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.radio import city_map_for

    cm = city_map_for(CityConfig(name="york", source="builtin"))
    oracle = "generalist_oracle"
    ref = bench.references(cm, [], oracle)["crop_planner"]
    assert set(ref) == {"success", "G", "passes"} and ref["passes"] and ref["G"] > 0.5
    assert bench.references(cm, ["agent=cnn", "env.crop_coarse_m=80"], oracle)["crop_planner"] == ref
    assert (
        bench.references(cm, ["agent=cnn", "env.crop_cell_m=10", "env.crop_cells=31"], oracle)["crop_planner"] is None
    )


def test_the_untrained_network_is_a_baseline_the_criterion_rejects(bench):
    """The planning network before any learning costs every point the same: a shortest path, blind."""
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.radio import city_map_for

    cm = city_map_for(CityConfig(name="york", source="builtin"))
    ref = bench.references(cm, [], "generalist_oracle")["untrained_network"]
    assert ref["success"] == 1.0 and not ref["passes"] and ref["G"] < 0.2


def test_on_the_twin_task_every_reference_fails_and_the_best_prior_planner_is_named(bench):
    """The twin generalist's references: the crop planner on the prior's crop, the mapping learner
    before it learnt anything, and the best of the twin's no-learning planners: none passes."""
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.radio import city_map_for

    cm = city_map_for(CityConfig(name="york", source="builtin"), prior="analytic")
    ref = bench.references(cm, [])
    assert not ref["crop_planner"]["passes"] and not ref["untrained_network"]["passes"]
    best = ref["best_prior_planner"]
    assert not best["passes"] and best["planners_passing"] == 0 and best["G"] < 0.5
    assert best["G"] >= ref["crop_planner"]["G"] - 1e-9  # the crop planner on the prior is one of them
