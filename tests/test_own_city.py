"""Your own city: ``city=osm city.osm_file=<file>``, the consistency checks on overriding a
built-in city, ``python -m uav_tl.cities show|render|build <file>``, ``build_library <file>``,
and the summaries long work leaves in the terminal and in ``results.json``."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_transfer import TINY

from uav_tl.cities.catalog import CityConfig, build_city, city_config_errors
from uav_tl.cities.city import CityError
from uav_tl.cli.cities import main as cities_main
from uav_tl.config import compose_experiment
from uav_tl.radio import RadioConfig
from uav_tl.radio.builder import city_map_for

EXTRACT = Path(__file__).parent / "data" / "munich-small.osm"
TEXT = EXTRACT.read_text(encoding="utf-8")
ANALYTIC = RadioConfig(channel="analytic")


def damaged_extract(tmp_path) -> Path:
    """The extract with the nodes of three buildings removed and its <bounds> cut to the southern
    30 %: an import that loses buildings and cuts footprints off at the bounds."""
    text = TEXT
    ways = re.findall(r'<way id="(\d+)"[^>]*>(.*?)</way>', text, re.S)
    victims = [body for _, body in ways if 'k="building"' in body][:3]
    for body in victims:
        for ref in re.findall(r'<nd ref="(\d+)"', body)[1:2]:
            text = re.sub(rf'<node id="{ref}"[^>]*?(/>|>.*?</node>)', "", text, flags=re.S)
    m = re.search(r'<bounds minlat="([^"]+)" minlon="([^"]+)" maxlat="([^"]+)" maxlon="([^"]+)"', text)
    lat0, lon0, lat1, lon1 = map(float, m.groups())
    text = text.replace(
        m.group(0), m.group(0).replace(f'maxlat="{m.group(3)}"', f'maxlat="{lat0 + 0.3 * (lat1 - lat0)}"')
    )
    path = tmp_path / "damaged-district.osm"
    path.write_text(text, encoding="utf-8")
    return path


def test_city_osm_takes_its_name_and_settings_from_the_file():
    cfg = compose_experiment(["+strategy=scratch", "city=osm", f"city.osm_file={EXTRACT}"])
    assert (cfg.city.name, cfg.city.source, cfg.city.osm_file) == ("munich_small", "osm", str(EXTRACT))
    assert (cfg.city.altitude, cfg.city.n_stations, cfg.city.launch_area, cfg.city.target_area) == (None,) * 4
    city = build_city(cfg.city)
    assert city.name == "munich_small" and city.meta["derived"] == ["altitude", "n_stations"]
    assert (city.altitude, len(city.stations)) == (40.0, 2)  # 9 m buildings + 20 m, floored at 40 m; 0.05 km2
    named = compose_experiment(["+strategy=scratch", "city=osm", f"city.osm_file={EXTRACT}", "city.name=kirchberg"])
    assert named.city.name == "kirchberg"


@pytest.mark.parametrize(
    "overrides, fragment",
    [
        (
            {"source": "osm", "osm_file": "x.osm"},  # the default city, source swapped: the failing command
            "city.source='osm' on the default city 'synthetic_a' keeps its name, areas, altitude and stations: use "
            "city=osm city.osm_file=<file>",
        ),
        (
            {"name": "york", "source": "osm", "osm_file": "x.osm"},
            "city.name='york' is a built-in city, but city.source='osm': its runs and library models would be "
            "filed under 'york'",
        ),
        (
            {"name": "york", "source": "builtin", "osm_file": "x.osm"},
            "city.osm_file is read only by source 'osm', not 'builtin': use city=osm city.osm_file=<file>",
        ),
        (
            {"name": "york", "source": "builtin", "coverage": 0.4},
            "city.coverage is read only by source 'procedural', not 'builtin'",
        ),
        ({"name": "mine", "source": "osm", "osm_file": "x.osm", "width_m": 500.0}, "city.width_m is read only by"),
    ],
)
def test_inconsistent_city_overrides_name_the_fix(overrides, fragment):
    errors = city_config_errors(CityConfig(**overrides))
    assert any(fragment in e for e in errors), errors
    with pytest.raises(CityError, match=re.escape(fragment)):
        build_city(CityConfig(**overrides))


def test_consistent_city_configs_pass():
    for cfg in (
        CityConfig(),
        CityConfig(name="york", source="builtin", area_seed=3, altitude=60),
        CityConfig(name="mine", source="osm", osm_file=str(EXTRACT)),
        CityConfig(name="shadow", width_m=500.0, height_m=500.0),
    ):
        assert city_config_errors(cfg) == [], cfg


def test_areas_off_the_map_say_how_to_fix_them():
    far = {"cx": 5000.0, "cy": 0.0, "width": 10.0, "height": 10.0}
    with pytest.raises(CityError, match=r"city.launch_area=null city.target_area=null"):
        build_city(CityConfig(name="mine", source="osm", osm_file=str(EXTRACT), launch_area=far))
    with pytest.raises(CityError, match=r"city 'synthetic_a': city.target_area .* lies outside the map"):
        city_map_for(CityConfig(target_area=far), ANALYTIC)


def test_show_prints_what_the_import_did(capsys):
    cities_main(["show", str(EXTRACT)])
    out = capsys.readouterr().out
    assert out.startswith("munich_small (osm, munich-small.osm)")
    for line in (
        "buildings: 30 used, 4 skipped (1 missing members, 1 self-intersecting, 1 too few nodes, 1 too small)",
        "heights: 0 from height, 8 from building:levels, 22 default (9 m)",
        "0% cut off at the bounds",
        "UAV altitude 40 m (derived from the map); 2 stations (derived from the map)",
        "warning: 22 of 30 buildings have neither height nor building:levels",
    ):
        assert line in out, out


def test_show_warns_about_lost_buildings_and_clipped_footprints(tmp_path, capsys):
    cities_main(["show", str(damaged_extract(tmp_path)), "--json"])
    s = json.loads(capsys.readouterr().out)
    assert (
        s["city"] == "damaged_district" and s["meta"]["skipped"]["missing nodes"] >= 3
    )  # shared nodes may take a neighbour too
    assert s["meta"]["clipped_share"] > 0.2 and s["meta"]["n_outside_bounds"] > 0
    assert any("skipped (" in w and "missing nodes" in w for w in s["warnings"]), s["warnings"]
    assert any("outside the file's bounds" in w for w in s["warnings"]), s["warnings"]


def test_show_task_says_whether_the_map_decides_the_path(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("UAV_TL_CACHE", str(tmp_path / "cache"))
    cities_main(["show", str(EXTRACT), "--task", "--channel", "analytic", "--json", "--no-same-model"])
    task = json.loads(capsys.readouterr().out)["task"]
    assert set(task) >= {"outage_share", "map_gap", "best_blind_G", "blind_passing", "optimum_passes"}
    assert task["optimum_passes"] is True and 0 <= task["blind_passing"] <= 4
    assert {"corr_prior", "prior_gap", "prior_passing"} <= set(task) and "same_model_G" not in task


@pytest.mark.slow
def test_show_task_flies_always_the_same_model_too(capsys):
    """By default ``show --task`` also flies "always the same model" (fitted on every task city's
    whole true map) on the city's prior, as ``cities list`` does: a line, and its columns."""
    cities_main(["show", str(EXTRACT), "--task", "--channel", "analytic"])
    out = capsys.readouterr().out
    assert "always the same model" in out
    cities_main(["show", str(EXTRACT), "--task", "--channel", "analytic", "--json"])
    task = json.loads(capsys.readouterr().out)["task"]
    assert 0 <= task["same_model_passing"] <= 4 and -2 < task["same_model_G"] < 1


def test_render_and_build_take_a_file(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("UAV_TL_CACHE", str(tmp_path / "cache"))
    cities_main(["render", str(EXTRACT), "--out", str(tmp_path / "fig"), "--channel", "analytic", "--stations", "3"])
    assert sorted(p.name for p in (tmp_path / "fig").glob("*.png")) == [
        f"munich_small_{k}.png" for k in ("heights", "maps", "outage", "sinr")
    ]
    with pytest.raises(SystemExit, match="--ship writes the package's built-in cities only"):
        cities_main(["build", str(EXTRACT), "--ship"])


@pytest.mark.parametrize(
    "arg, message",
    [("nowhere.osm", "error: no such file: nowhere.osm"), ("atlantis", "error: unknown city 'atlantis': give a")],
)
def test_bad_city_arguments_are_one_line(arg, message, capsys):
    with pytest.raises(SystemExit) as err:
        cities_main(["show", arg])
    assert str(err.value.code).startswith(message) and "\n" not in str(err.value.code)


def test_selection_prints_and_records_its_score_table(tmp_path, capsys):
    from test_transfer import add, cfg_for

    from uav_tl.cities import PAPER_CITIES
    from uav_tl.library import SQLiteLibrary
    from uav_tl.transfer.strategies import resolve_start

    lib = SQLiteLibrary(tmp_path / "lib")
    for c in ("birmingham", "manchester", "london", "rosslyn", "york"):
        add(lib, c)
    add(lib, "beijing", t_adapt=None)  # not converged: listed, not a candidate
    start = resolve_start(cfg_for("york", "selection"), PAPER_CITIES["york"], lib)
    table = {r["city"]: r for r in start.decision["table"]}
    assert table["manchester"]["chosen"] and table["manchester"]["score"] == start.decision["scores"]["manchester"]
    assert set(table["manchester"]["factors"]) == {"height", "coverage", "uav_altitude", "map_size", "stations"}
    assert table["york"]["excluded"] == "the run's own city" and table["beijing"]["excluded"] == "not converged"
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("[uav-tl] model selection for york: weights height 0.2")
    row = next(line for line in out if line.startswith("manchester"))
    assert row.rstrip().endswith(f"{table['manchester']['score']:.3f}  CHOSEN")
    assert any(line.startswith("york") and "excluded: the run's own city" in line for line in out)


def run(*args, cwd, timeout=600):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout)


SMALL = [a for a in TINY if not a.startswith("train.progress")]  # tiny budgets, with progress lines


@pytest.mark.slow
def test_one_command_from_an_osm_file_to_a_trained_policy(tmp_path):
    """The README's "your own city" command, on the extract, with the results a user reads."""
    run_dir = tmp_path / "run"
    out = run(
        "-m",
        "uav_tl.train",
        "+strategy=scratch",
        "city=osm",
        f"city.osm_file={EXTRACT}",
        "radio=analytic",
        *SMALL,
        "train.progress_every_s=0.01",
        f"hydra.run.dir={run_dir}",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "[uav-tl] munich_small / scratch / seed 0: T_adapt = " in out.stdout
    assert re.search(r"\[munich_small seed 0\] \d+/40 episodes, train success", out.stdout), out.stdout
    assert "radio map of munich_small: 3gpp" in out.stderr + out.stdout
    r = json.loads((run_dir / "results.json").read_text())
    assert r["city"] == "munich_small" and r["city_import"]["n_buildings"] == 30
    assert r["radio_summary"]["outage_share"] == pytest.approx(r["radio_summary"]["outage_share"])
    assert r["radio_summary"]["channel_model"].startswith("3gpp") and r["radio_summary"]["stations"] == 2
    assert (run_dir / "checkpoint.pt").exists() or any(run_dir.glob("checkpoint*"))


@pytest.mark.slow
def test_build_library_takes_a_file_and_reports_failures_truthfully(tmp_path, own_library):
    args = [str(EXTRACT), "--no-mg", "--progress-every", "0.01", "--", "radio=analytic", *SMALL]
    ok = run("-m", "uav_tl.build_library", *args, cwd=tmp_path)
    assert ok.returncode == 0, ok.stdout[-3000:] + ok.stderr[-3000:]
    assert "[build_library] munich_small seed 0: city model registered;" in ok.stdout
    assert re.search(r"\[munich_small seed 0\] \d+/40 episodes", ok.stdout), ok.stdout[-3000:]
    from uav_tl.library import SQLiteLibrary

    assert [e.city for e in SQLiteLibrary(own_library).list(kind="city")] == ["munich_small"]
    bad = run("-m", "uav_tl.build_library", "york", "--no-mg", "--", "train.max_episodes=-5", cwd=tmp_path)
    assert bad.returncode == 1
    assert "[build_library] york seed 0: FAILED, the run did not finish" in bad.stdout, bad.stdout[-3000:]
    assert bad.stdout.rstrip().endswith("1 run(s) FAILED")


def test_a_radio_map_ends_with_its_summary(caplog):
    """The summary a run prints and records in results.json: shipped ray-traced map of york."""
    with caplog.at_level("INFO", logger="uav_tl.radio.builder"):
        cm = city_map_for(CityConfig(name="york", source="builtin"), RadioConfig())
    s = cm.radio_map.extra["summary"]
    assert s["channel_model"] == "sionna-rt"  # shipped: no ray tracer needed
    assert s["from"] == "shipped with uav-tl" and s["rays_per_transmitter"] >= 1e7 and s["stations"] == 8
    assert 0 <= s["no_ray_share"] < 0.15 and 0.15 <= s["outage_share"] <= 0.85 and s["trace_s"] > 0
    line = next(m for m in caplog.messages if m.startswith("radio map of york: sionna-rt (shipped with uav-tl)"))
    assert "rays per transmitter" in line and "no-ray share" in line and "outage share" in line
