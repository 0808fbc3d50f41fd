"""``python -m uav_tl.cities``: the features table, figures, and one-line errors."""

import json
import subprocess
import sys

import pytest

from uav_tl.cli.cities import main


def test_list_prints_every_builtin_city_with_its_features(capsys):
    from uav_tl.cities.catalog import builtin_names

    main(["list", "--json", "--features-only"])
    rows = json.loads(capsys.readouterr().out)
    assert [r["city"] for r in rows] == builtin_names()
    for r in rows:
        assert r["area_m2"] > 0 and 0 < r["coverage"] < 1 and r["max_height"] >= r["mean_height"] > 0
        assert r["n_stations"] >= 1 and 40 <= r["uav_altitude"] <= 200
    york = next(r for r in rows if r["city"] == "york")
    assert york["coverage"] == pytest.approx(0.4918, rel=0.02) and york["n_stations"] == 8


@pytest.mark.slow
def test_list_shows_how_much_the_map_matters(capsys):
    """The task's checks (docs/task.md) and the twin task's (docs/twin.md), per task city."""
    from uav_tl.cities.catalog import NOT_TASK_CITIES, task_city_names

    main(["list"])
    lines = capsys.readouterr().out.splitlines()
    header = lines[0].split()
    twin = (
        "corr_prior",
        "outage_prior",
        "prior_gap",
        "best_prior_planner_G",
        "prior_passing",
        "same_model_G",
        "same_model_passing",
    )
    for col in (
        "outage_share",
        "map_gap",
        "best_blind_policy",
        "best_blind_G",
        "blind_passing",
        "optimum_passes",
        *twin,
    ):
        assert col in header
    rows = {ln.split()[0]: ln.split() for ln in lines[1:] if ln.split() and ln.split()[0] in task_city_names()}
    assert set(rows) == set(task_city_names())
    for name, cells in rows.items():
        got = dict(zip(header, cells))
        assert got["blind_passing"] == "0" and got["optimum_passes"] == "yes", name
        assert float(got["map_gap"]) >= 1.15 and 0.15 <= float(got["outage_share"]) <= 0.85, name
        # the twin task (docs/twin.md): no planner on the default prior meets the criterion, and
        # planning on it leaves at least 5 % of the cost to win back
        assert got["prior_passing"] == "0" and float(got["prior_gap"]) >= 1.05, name
        # nor does "always the same model": the prior corrected by one model fitted on every city's map
        assert got["same_model_passing"] == "0", name
    assert any(ln.startswith(f"{n} is not a task city") for n in NOT_TASK_CITIES for ln in lines)


def test_render_writes_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("UAV_TL_CACHE", str(tmp_path / "cache"))
    main(["render", "beijing", "--out", str(tmp_path), "--channel", "analytic"])
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["beijing_heights.png", "beijing_maps.png", "beijing_outage.png", "beijing_sinr.png"]
    assert all((tmp_path / n).stat().st_size > 20_000 for n in names)


def test_unknown_city_is_one_line():
    out = subprocess.run([sys.executable, "-m", "uav_tl.cities", "render", "atlantis"], capture_output=True, text=True)
    assert out.returncode != 0
    assert out.stderr.strip().startswith("error: unknown city 'atlantis'") and "\n" not in out.stderr.strip()


@pytest.mark.slow
def test_maps_reports_every_shipped_map(capsys):
    main(["maps", "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert all(r["shipped"] for r in rows), [r["city"] for r in rows if not r["shipped"]]
    for r in rows:
        # London's twin (70 m under towers up to 293 m) leaves 27 % of station-cell pairs without a ray
        # at the 4e7-ray cap (docs/limits.md, "Status and limits"); every other map under 15 %
        assert 0 <= r["no_ray_fraction"] < (0.3 if r["city"] == "london" else 0.15) and r["rays_per_station"] >= 1e7
        assert 0 <= r["outage_cells"] <= 1 and 0 < r["mean_psi"] < 1
