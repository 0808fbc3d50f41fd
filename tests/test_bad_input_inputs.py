"""Bad inputs get one clear line (or a warning and a working fallback) and leave stored state as it was:
an OSM file whose extent is world-sized, a radio-map cache that cannot be written, and unknown
option values on the command lines of reproduce, continual and build_library."""

import errno
import importlib
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import exit_message
from test_city import small_city

from uav_tl import atomic
from uav_tl.cities import osm
from uav_tl.cities.geometry import Window
from uav_tl.cities.osm import MAX_MAP_AREA_M2, OsmError, osm_city
from uav_tl.radio import GainMapCache, RadioConfig, builder, gain_map_for
from uav_tl.radio.analytic import CHANNEL_MODEL
from uav_tl.radio.builder import CacheWarning

M_PER_DEG_LAT, M_PER_DEG_LON = 111195.0, 74403.0  # about 48 N


def osm_text(bounds: str = "", far_node: bool = False, tags: dict | None = None) -> str:
    """A 10 m x 10 m building near (48 N, 11 E), with optional <bounds>, a stray node 100 km away and
    more tags."""
    corners = [(0, 0), (10, 0), (10, 10), (0, 10)]
    nodes = "".join(
        f'<node id="{i}" lat="{48 + y / M_PER_DEG_LAT:.9f}" lon="{11 + x / M_PER_DEG_LON:.9f}"/>'
        for i, (x, y) in enumerate(corners, start=1)
    )
    if far_node:
        nodes += '<node id="9" lat="48.9" lon="12.0"/>'
    way = (
        '<way id="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="4"/><nd ref="1"/><tag k="building" v="yes"/>'
        + "".join(f'<tag k="{k}" v="{v}"/>' for k, v in (tags or {}).items())
        + "</way>"
    )
    return f"<?xml version='1.0'?><osm version='0.6'>{bounds}{nodes}{way}</osm>"


def no_raster(*args, **kwargs):
    raise AssertionError("a raster was allocated for a map over the limit")


# 1. OSM extents --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "bounds, far_node, source",
    [
        ('<bounds minlat="-90" maxlat="90" minlon="-180" maxlon="180"/>', False, "<bounds>"),  # the whole world
        ('<bounds minlat="47.97" maxlat="48.03" minlon="10.96" maxlon="11.04"/>', False, "<bounds>"),  # 6.7 x 6 km
        ("", True, "nodes"),  # no <bounds>: the nodes' extent, stretched by a stray node
    ],
)
def test_an_oversized_osm_extent_is_refused_before_any_raster(tmp_path, monkeypatch, bounds, far_node, source):
    path = tmp_path / "huge.osm"
    path.write_text(osm_text(bounds, far_node))
    monkeypatch.setattr(osm, "rasterise", no_raster)
    with pytest.raises(OsmError) as err:
        osm_city(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and source in msg, msg
    assert f"{MAX_MAP_AREA_M2 / 1e6:g} km²" in msg and "more than" in msg, msg


def test_the_limit_is_25_km2_and_a_small_window_on_huge_bounds_is_fine(tmp_path):
    assert MAX_MAP_AREA_M2 == 25e6
    path = tmp_path / "huge.osm"
    path.write_text(osm_text('<bounds minlat="47.97" maxlat="48.03" minlon="10.96" maxlon="11.04"/>'))
    city = osm_city(path, window=Window(-200, -200, 400, 400, 5.0), n_stations=1)  # the window sets the map
    assert city.heights.shape == (80, 80) and city.heights.max() > 0
    with pytest.raises(OsmError, match="the given window's area is 36.0 km²"):
        osm_city(path, window=Window(-3000, -3000, 6000, 6000, 5.0))


@pytest.mark.parametrize(
    "tags, height, bad",
    [
        ({"building:levels": "1e9"}, 9.0, "1 building:levels tags"),  # was 3e9 m, with no warning
        ({"building:levels": "400"}, 9.0, "1 building:levels tags"),  # 1 200 m
        ({"building:levels": "330", "roof:levels": "4"}, 9.0, "1 building:levels tags"),  # 1 002 m with its roof
        ({"height": "3000000000"}, 9.0, "1 height tags"),
        ({"height": "3000000000", "building:levels": "4"}, 12.0, "1 height tags"),
        ({"height": "1e9 m", "building:levels": "1e9"}, 9.0, "1 height and 1 building:levels tags"),
    ],
)
def test_a_building_taller_than_any_is_ignored_with_a_warning(tmp_path, tags, height, bad):
    """Levels are bounded as heights are: a tag over 1 000 m (taller than any building) is ignored like
    an unreadable one, counted, and ``cities show`` warns about it in one line."""
    from uav_tl.cities.osm import MAX_BUILDING_HEIGHT_M, import_warnings

    path = tmp_path / "tower.osm"
    path.write_text(osm_text(tags=tags))
    city = osm_city(path, window=Window(-200, -200, 400, 400, 5.0), n_stations=1)
    assert city.heights.max() == pytest.approx(height) and city.features().max_height <= MAX_BUILDING_HEIGHT_M
    (warning,) = [w for w in import_warnings(city.meta) if "give no height" in w]
    assert warning.startswith(bad) and "over 1000 m" in warning and "\n" not in warning
    ok = tmp_path / "ok.osm"
    ok.write_text(osm_text(tags={"building:levels": "300"}))  # 900 m: tall, but a height a building can have
    assert osm_city(ok, window=Window(-200, -200, 400, 400, 5.0), n_stations=1).heights.max() == 900.0


# 2. the radio-map cache ------------------------------------------------------------------------
def cache_files(root) -> dict:
    """Everything under root (hidden .tmp files included): path -> bytes, or 'dir'."""
    if not root.exists():
        return {}
    return {p: ("dir" if p.is_dir() else p.read_bytes()) for p in root.rglob("*")}


def uncached_map(city, radio):
    return builder.analytic_gain_map(city, radio).gain_db


def make_map_warning_once(city, radio) -> np.ndarray:
    """The map, checked to be announced by exactly one one-line CacheWarning naming the cache folder,
    and a second make of it silent."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gm = gain_map_for(city, radio)
        again = gain_map_for(city, radio)
    cache_warnings = [str(w.message) for w in caught if issubclass(w.category, CacheWarning)]
    assert len(cache_warnings) == 1, cache_warnings
    assert radio.cache_dir in cache_warnings[0] and "\n" not in cache_warnings[0]
    assert "without caching" in cache_warnings[0]
    np.testing.assert_array_equal(gm.gain_db, again.gain_db)
    return gm.gain_db


def erofs(*args, **kwargs):
    raise OSError(errno.EROFS, os.strerror(errno.EROFS))


def read_only(monkeypatch):
    """Folders and files cannot be made, as on a read-only mount (also as root, whom chmod does not stop)."""
    monkeypatch.setattr(atomic.tempfile, "mkstemp", erofs)
    monkeypatch.setattr(atomic.os, "mkdir", erofs)  # Path.mkdir(exist_ok=True) still accepts an existing folder


@pytest.mark.parametrize("how", ["EROFS, folder exists", "EROFS, folder missing", "chmod 0555"])
def test_a_read_only_cache_makes_the_map_uncached_with_one_warning(tmp_path, monkeypatch, how):
    root = tmp_path / "cache"
    if how != "EROFS, folder missing":
        root.mkdir()
    radio = RadioConfig(channel="analytic", cache_dir=str(root))
    city = small_city()
    expected = uncached_map(city, radio)
    if how == "chmod 0555":
        root.chmod(0o555)
    if how != "chmod 0555" or os.access(root, os.W_OK):  # as root chmod does not block writes: simulate it
        read_only(monkeypatch)
    try:
        np.testing.assert_array_equal(make_map_warning_once(city, radio), expected)
        assert cache_files(root) == {}
    finally:
        if root.exists():
            root.chmod(0o755)  # so that pytest can remove tmp_path


def test_a_folder_where_the_cache_file_goes_leaves_no_tmp_file(tmp_path):
    root = tmp_path / "cache"
    radio = RadioConfig(channel="analytic", cache_dir=str(root))
    city = small_city()
    blocker = GainMapCache(root).path(city, builder.map_key(city, CHANNEL_MODEL, radio))
    blocker.mkdir(parents=True)
    (blocker / "keep.txt").write_text("not a cache file")
    before = cache_files(root)
    np.testing.assert_array_equal(make_map_warning_once(city, radio), uncached_map(city, radio))
    assert cache_files(root) == before  # no .tmp file, the folder and its content untouched


def write(path, data: bytes = b"x") -> None:
    with atomic.atomic_write(path) as fh:
        fh.write(data)


def test_atomic_write_leaves_nothing_behind_when_it_fails(tmp_path, monkeypatch):
    target = tmp_path / "out.npz"
    target.mkdir()  # the rename onto a folder fails
    with pytest.raises(IsADirectoryError):
        write(target)
    assert [p.name for p in tmp_path.iterdir()] == ["out.npz"] and not any(target.iterdir())
    read_only(monkeypatch)  # the temporary file cannot even be made
    with pytest.raises(OSError) as err:
        write(tmp_path / "other.txt")
    assert err.value.errno == errno.EROFS
    assert [p.name for p in tmp_path.iterdir()] == ["out.npz"]


def test_a_failed_clean_up_does_not_hide_the_error(tmp_path, monkeypatch):
    target = tmp_path / "out.npz"
    target.mkdir()
    with monkeypatch.context() as m, pytest.raises(IsADirectoryError):
        m.setattr(atomic.os, "unlink", erofs)
        write(target)


# 3. command lines ------------------------------------------------------------------------------
def run_module(module: str, *args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def one_line_failure(r: subprocess.CompletedProcess) -> str:
    out = (r.stderr + r.stdout).strip()
    assert r.returncode != 0, out
    assert "Traceback" not in out and len(out.splitlines()) == 1, out
    return out


@pytest.mark.parametrize(
    "module, args, message",
    [
        (
            "uav_tl.reproduce",
            ["preset=nonexistent"],
            "uav-tl: unknown preset 'nonexistent' (available: paper, quick, real, smoke)",
        ),
        ("uav_tl.continual", ["cl=nonexistent"], "uav-tl: unknown cl 'nonexistent' (available: paper, quick)"),
    ],
)
def test_hydra_commands_report_config_errors_in_one_line(tmp_path, monkeypatch, module, args, message):
    monkeypatch.chdir(tmp_path)
    main = importlib.import_module(f"{module}.__main__").main
    out = exit_message(monkeypatch, main, *args, f"hydra.run.dir={tmp_path / 'run'}")
    assert message in out and "\n" not in out
    assert list(tmp_path.iterdir()) == []  # no run folder, no outputs


def test_build_library_names_an_unknown_city_before_touching_the_library(tmp_path, own_library):
    out = one_line_failure(run_module("uav_tl.build_library", "atlantis", "--library", str(own_library), cwd=tmp_path))
    assert out.startswith("uav-tl: unknown city 'atlantis' (available: ") and "york" in out, out
    assert not own_library.exists()


@pytest.mark.parametrize(
    "override, message",
    [
        ("jobs=many", "Error merging override jobs=many; Value 'many' of type 'str' could not be converted to Integer"),
        (
            "jbos=3",
            "Could not override 'jbos'; To append to your config use +jbos=3; Key 'jbos' not in 'ReproduceConfig'",
        ),
        ("preset", "Error parsing override 'preset'; missing EQUAL at '<EOF>'"),
        (
            "hydra/launcher=nonexistent",
            "unknown hydra/launcher 'nonexistent' (available: basic, joblib, submitit_local, submitit_slurm)",
        ),
    ],
)
def test_other_config_errors_are_one_line_too(override, message):
    from uav_tl.cli.config_errors import config_error

    error = config_error("reproduce", [override])
    assert error is not None and message in error and "\n" not in error, error
    assert config_error("reproduce", ["preset=smoke", "jobs=1"]) is None
    assert config_error("reproduce", ["--help", override]) is None  # Hydra's own flags are left to Hydra


# 4. names that would put folders and files elsewhere ----------------------------------------------
EXTRACT = Path(__file__).parent / "data" / "munich-small.osm"
ESCAPING = "is not a usable name: it names folders and files"
SMALL = ["train.max_episodes=1", "train.num_envs=4"]  # were the name let through, a run of a moment


@pytest.mark.parametrize(
    "module, args, message",
    [
        ("uav_tl.train", ["+strategy=scratch", "city=york", "city.name=../../../x", *SMALL], "city.name='../../../x'"),
        (
            "uav_tl.train",
            ["+strategy=scratch", "city=osm", f"city.osm_file={EXTRACT}", "city.name=../../../escaped_osm"]
            + ["radio=analytic", *SMALL],
            "city.name='../../../escaped_osm'",
        ),
        ("uav_tl.train", ["+strategy=scratch", "city=york", "city.name=/tmp/abs", *SMALL], "city.name='/tmp/abs'"),
        ("uav_tl.train", ["-m", "+strategy=scratch", "city=york", "city.name=york,../../x", *SMALL], "'../../x'"),
        ("uav_tl.continual", ["new_city=../../../x"], "new_city='../../../x'"),
        ("uav_tl.reproduce", ["preset.name=../../../x"], "preset.name='../../../x'"),
        ("uav_tl.reproduce", ["preset.experiments.paper.new_cities=[york,../../x]"], "new_cities='../../x'"),
    ],
    ids=["york", "osm", "absolute", "multirun", "continual", "reproduce preset", "reproduce city"],
)
def test_a_name_that_would_escape_is_refused_before_hydra_makes_a_folder(tmp_path, monkeypatch, module, args, message):
    """``city.name=../../../x`` (and the other names that name folders) is refused in one line before
    Hydra creates its run folder: nothing is made outside the working folder, nor in it, nor in the
    radio-map cache or the library."""
    cwd = tmp_path / "a" / "b" / "c"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("UAV_TL_CACHE", str(cwd / "cache"))
    main = importlib.import_module(module if module == "uav_tl.train" else f"{module}.__main__").main
    out = exit_message(monkeypatch, main, *args)
    assert message in out and ESCAPING in out and "\n" not in out, out
    made = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert made == ["a", "a/b", "a/b/c"], made


def test_a_city_named_to_escape_is_refused_wherever_it_is_used(tmp_path):
    """Defence in depth: the same name check where a city is built, imported from a file, cached and
    filed in the library (a caller of the Python API skips the command line's check)."""
    from types import SimpleNamespace

    from uav_tl.cities import CityConfig, build_city
    from uav_tl.cities.city import CityError
    from uav_tl.library import LibraryError, ModelEntry, SQLiteLibrary
    from uav_tl.radio import RadioMapError

    bad = "../../escaped"
    with pytest.raises(CityError, match=ESCAPING):
        build_city(CityConfig(name=bad, source="osm", osm_file=str(EXTRACT)))
    with pytest.raises(CityError, match=ESCAPING):
        osm_city(EXTRACT, name=bad)  # the importer's City checks its name
    with pytest.raises(RadioMapError, match=ESCAPING):
        GainMapCache(tmp_path / "cache").path(SimpleNamespace(name=bad), "0" * 20)
    lib = SQLiteLibrary(tmp_path / "lib")
    features = osm_city(EXTRACT).features().as_dict()
    with pytest.raises(LibraryError, match=ESCAPING):
        lib.add(
            ModelEntry(city=bad, kind="city", features=features, network={"obs_dim": 4, "hidden": [4], "n_actions": 4}),
            {},
        )
    assert len(lib) == 0 and list((tmp_path / "lib" / "weights").iterdir()) == []
    assert not (tmp_path / "cache").exists()
