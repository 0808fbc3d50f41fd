"""The protocol's figures: every section is drawn from a small summary (one tiny real run, the
rest synthetic run records), and missing data (no CL, unconverged runs, None values) is skipped
without a crash."""

import copy

import numpy as np
import pytest
from conftest import small_config

from uav_tl.reproduce import figures as F

MIN_BYTES = 10_000


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    """One tiny finished training run (its folder holds checkpoint.pt and config.json)."""
    from uav_tl.training import Experiment

    run_dir = tmp_path_factory.mktemp("run") / "scratch-s0"
    cfg = small_config(max_episodes=40)
    cfg.library.register = "none"
    cfg.library.history = False
    results = Experiment(cfg, run_dir).run()
    return run_dir, results


def _curve(episodes, success, regret=True, reward=True):
    pts = []
    for e, s in zip(episodes, success):
        p = {
            "episodes": e,
            "success_rate": s,
            "regret_ratio": (1.0 + 0.3 * (1 - s)) if (regret and s > 0) else None,
            "steps": 40.0,
            "outage_count": 3.0,
            "psi_sum": 5.0,
        }
        if reward:
            p["reward"] = -10.0 + 9.0 * s
        pts.append(p)
    return pts


def _run(city, label, seed, t_adapt, budget=400, speed=1.0, run_dir=None, strategy="transfer"):
    eps = [int(e) for e in np.linspace(0, budget if t_adapt is None else t_adapt + 50, 6)]
    succ = [min(1.0, 0.1 + speed * i / 5) if t_adapt is not None else 0.1 * i / 5 for i in range(6)]
    curve = _curve(eps, succ)
    return {
        "key": f"{city}-{label}-{seed}",
        "city": city,
        "label": label,
        "strategy": strategy,
        "source": None if label == "scratch" else label,
        "seed": seed,
        "t_adapt": t_adapt,
        "converged": t_adapt is not None,
        "budget": budget,
        "episodes": eps[-1],
        "wall_s": 3.0,
        "curve": curve,
        "final": curve[-1],
        "zero_shot_success": curve[0]["success_rate"],
        "run_dir": run_dir,
    }


@pytest.fixture(scope="module")
def summary(real_run):
    run_dir, results = real_run
    city = results["city"]  # synthetic_small: a map without geometry
    real = {
        "key": "real",
        "city": city,
        "label": "scratch",
        "strategy": "scratch",
        "source": None,
        "seed": 0,
        "t_adapt": results["t_adapt_episodes"],
        "converged": results["converged"],
        "budget": 40,
        "episodes": results["counters"]["episodes"],
        "wall_s": results["counters"]["wall_s"],
        "curve": results["curve"],
        "final": results["final"],
        "zero_shot_success": None,
        "run_dir": str(run_dir),
    }
    selected = dict(real, label="york", strategy="transfer", source="york", key="real-york")
    runs = [
        real,
        selected,
        _run(city, "scratch", 1, 300, strategy="scratch"),
        _run(city, "york", 1, None),  # did not converge
        _run(city, "M_G", 0, 200, speed=1.5, strategy="mg"),
        _run(city, "M_G", 1, 250, strategy="mg"),
    ]
    log = [
        {
            "round": r,
            "mg_city": {"success_rate": 0.5 + r / 400, "regret_ratio": None},
            "new_city": {"success_rate": 0.2 + r / 300, "regret_ratio": 1.2},
        }
        for r in (0, 50, 100)
    ]
    exp = {
        "title": "test experiment",
        "library_cities": ["york"],
        "mg_city": "synthetic_average",
        "new_cities": [city],
        "features": {"york": {"uav_altitude": 50.0, "n_stations": 8}},
        "similarity": {
            "rows": [city],
            "cols": ["york", "other"],
            "matrix": [[0.72, None]],
            "tau": 0.6,
            "selected": {city: "york"},
        },
        "library_runs": [],
        "stages": {
            city: {
                "library": ["york"],
                "decision": {"chosen": "york", "fallback": False, "tau": 0.6},
                "naive": {"0": "york", "1": "M_G"},
                "runs": runs,
            }
        },
        "cl": {
            "versions": [
                {"label": "M_G", "version": 1, "folded": [], "log": []},
                {"label": "M_G^1", "version": 2, "folded": [city], "log": log},
            ],
            "target": city,
            "runs": [_run(city, lab, s, t, strategy="mg") for lab, t in (("M_G", 300), ("M_G^1", 200)) for s in (0, 1)],
        },
    }
    return {
        "preset": {"name": "test", "seeds": [0, 1]},
        "experiments": {"paper": exp},
        "cost": {
            "stages": [
                {
                    "experiment": "paper",
                    "stage": "library",
                    "cpu_hours": 0.01,
                    "wall_s": 36.0,
                    "episodes": 800,
                    "runs": 2,
                },
                {"experiment": "paper", "stage": city, "cpu_hours": 0.02, "wall_s": 72.0, "episodes": 1600, "runs": 6},
            ],
            "total_cpu_hours": 0.03,
            "total_episodes": 2400,
            "paper_s_per_episode": 14.0,
        },
    }


def _check_png(path):
    import matplotlib.image as mpimg

    assert path.is_file(), path
    assert path.stat().st_size > MIN_BYTES, (path, path.stat().st_size)
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(img[..., :3].std()) > 0.02  # not a blank canvas


def test_strategy_runs_derives_selection_and_naive(summary):
    stage = next(iter(summary["experiments"]["paper"]["stages"].values()))
    groups = F.strategy_runs(stage)
    assert list(groups) == ["scratch", "york", "M_G", "selection", "naive"]
    assert groups["selection"] == groups["york"]
    assert sorted((r["seed"], r["label"]) for r in groups["naive"]) == [(0, "york"), (1, "M_G")]
    fallback = dict(stage, decision={"chosen": None, "fallback": True})
    assert F.strategy_runs(fallback)["selection"] == groups["M_G"]


def test_make_figures_draws_every_section(summary, tmp_path, real_run):
    run_dir, _ = real_run
    before = sorted((p.name, p.stat().st_mtime_ns) for p in run_dir.iterdir())
    out = F.make_figures(summary, tmp_path, strict=True)
    assert set(out) == set(F.SECTIONS)
    names = {s: [p.name for p in ps] for s, ps in out.items()}
    city = summary["experiments"]["paper"]["new_cities"][0]
    assert names["radio_maps"] == ["paper_radio_maps.png"]
    assert names["curves"] == [f"paper_curves_{city}.png"]
    assert names["convergence_bars"] == [f"paper_convergence_{city}.png"]
    assert names["trajectories"] == [f"paper_trajectories_{city}.png"]
    assert names["similarity_heatmap"] == ["paper_similarity.png"]
    assert names["mg_curves"] == ["paper_mg_cl_rounds.png", f"paper_mg_curves_{city}.png"]
    assert names["cost"] == ["cost.png"]
    for paths in out.values():
        for p in paths:
            _check_png(p)
    # the run folder is only read
    assert sorted((p.name, p.stat().st_mtime_ns) for p in run_dir.iterdir()) == before


def test_optimal_path_matches_the_planner(real_run):
    from uav_tl.env.planner import OptimalPlanner, evaluation_pairs

    cfg = F._run_config(real_run[0])
    cm = F._city_map(cfg.city, cfg.radio)
    rm = cm.radio_map
    launches, targets = evaluation_pairs(
        cm.launch_area, cm.target_area, 4, 0, rm.origin, rm.cell_size, cfg.env.step_length
    )
    planner = OptimalPlanner(rm, cfg.env.step_length, cfg.env.reward.w_r)
    costs = planner.optimal_costs(launches, targets)
    paths = F.optimal_paths(planner, cm, cfg.env, launches, targets)  # the planner's policy, flown by the world
    for path, target, c in zip(paths, targets, costs):
        steps = np.abs(np.diff(path, axis=0)).sum(1)
        assert np.allclose(steps, cfg.env.step_length)  # one move per step
        assert np.linalg.norm(path[-1] - target) <= cfg.env.step_length + 1e-6
        ix = ((path[1:, 0] - rm.origin[0]) // rm.cell_size).astype(int)
        iy = ((path[1:, 1] - rm.origin[1]) // rm.cell_size).astype(int)
        assert np.isclose((1 + cfg.env.reward.w_r * rm.psi[iy, ix]).sum(), c)


def test_missing_data_is_skipped(summary, tmp_path):
    s = copy.deepcopy(summary)
    exp = s["experiments"]["paper"]
    exp["cl"] = None
    exp["similarity"] = {"rows": exp["new_cities"], "cols": ["york"], "matrix": [[None]], "tau": None}
    stage = next(iter(exp["stages"].values()))
    for r in stage["runs"]:
        r.update(t_adapt=None, converged=False, run_dir=None)
        for p in r["curve"]:
            p["regret_ratio"] = None
            p.pop("reward", None)
    stage["naive"] = {}
    s["experiments"]["real"] = None  # an experiment not run
    s["experiments"]["empty"] = {"new_cities": ["nowhere"], "stages": {}}
    del s["cost"]
    out = F.make_figures(s, tmp_path, strict=True)
    assert out["mg_curves"] == [] and out["cost"] == [] and out["trajectories"] == []
    assert len(out["curves"]) == len(out["convergence_bars"]) == len(out["similarity_heatmap"]) == 1
    for paths in out.values():
        for p in paths:
            _check_png(p)
    assert F.make_figures({}, tmp_path / "none", strict=True) == {k: [] for k in F.SECTIONS}


def test_the_generalist_has_a_colour_of_its_own(summary):
    stage = copy.deepcopy(next(iter(next(iter(summary["experiments"].values()))["stages"].values())))
    stage["runs"].append(dict(stage["runs"][0], label="generalist", source="generalist"))
    groups = F.strategy_runs(stage)
    assert list(groups)[-1] == "generalist"
    colours = F._colours(groups)
    assert colours["generalist"] == F._FIXED_COLOURS["generalist"]
    assert list(colours.values()).count(colours["generalist"]) == 1


def test_the_figures_fly_the_evaluations_rollout(real_run):
    """One greedy rollout: the figures' paths of a model are the flights its evaluation scores (same
    success, steps and cost per pair), and the planner's path is its greedy policy flown the same way."""
    from uav_tl.env.baselines import OptimalPolicy
    from uav_tl.training.evaluation import Evaluator

    cfg, actor = F.load_policy(real_run[0])
    cm = F._city_map(cfg.city, cfg.radio)
    ev = Evaluator(cm.radio_map, cfg.env, cm.launch_area, cm.target_area, cfg.eval, keep_costs_to_go=True)
    for policy in (actor, OptimalPolicy(ev.planner, ev.costs_to_go)):
        flown = F.greedy_paths(policy, cm, cfg.env, ev.launches, ev.targets)
        metrics = ev.evaluate(policy)
        assert np.mean([r["success"] for r in flown]) == metrics["success_rate"]
        assert np.mean([r["steps"] for r in flown]) == pytest.approx(metrics["steps"])
        assert all(len(r["path"]) == r["steps"] + 1 for r in flown)
    assert metrics["success_rate"] == 1.0 and metrics["regret_ratio"] == pytest.approx(1.0)  # the planner's
    optimal = F.optimal_paths(ev.planner, cm, cfg.env, ev.launches, ev.targets)
    assert all(np.array_equal(p, r["path"]) for p, r in zip(optimal, flown))
