"""Offline OSM import (uav_tl.cities.osm) on the shared Munich-named extract and on hand-made files."""

import bz2
import math
import re
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from uav_tl.cities.city import CityError, default_areas
from uav_tl.cities.features import measure_features
from uav_tl.cities.geometry import Window, rasterise
from uav_tl.cities.osm import OsmError, osm_city, parse_height, read_osm

EXTRACT = Path(__file__).parent / "data" / "munich-small.osm"
TEXT = EXTRACT.read_text(encoding="utf-8")
WAYS = dict(re.findall(r'<way id="(\d+)"[^>]*>(.*?)</way>', TEXT, re.S))
RELATIONS = dict(re.findall(r'<relation id="(\d+)"[^>]*>(.*?)</relation>', TEXT, re.S))
NODES = {
    i: (float(lat), float(lon)) for i, lat, lon in re.findall(r'<node id="(\d+)" lat="([^"]+)" lon="([^"]+)"', TEXT)
}
# Candidates the file itself rejects: a one-node way, an outline clipped into a self-intersecting
# ring, a 0.007 m2 sliver triangle, and a Berlin building relation whose member ways are absent.
EXPECTED_SKIPS = {"275490779": "too few nodes", "275490781": "self-intersecting", "514007867": "too small"}


def is_building(body: str) -> bool:
    m = re.search(r'<tag k="building" v="([^"]*)"', body)
    return bool(m) and m.group(1) != "no"


def test_extract_imports_every_usable_building():
    building_ways = {i for i, body in WAYS.items() if is_building(body)}
    building_rels = {i for i, body in RELATIONS.items() if is_building(body) and 'v="multipolygon"' in body}
    assert (len(building_ways), len(building_rels)) == (33, 1)
    osm = read_osm(EXTRACT)
    assert len(osm.buildings) + sum(osm.skipped.values()) == len(building_ways) + len(building_rels)
    assert set(osm.ids) == {f"way/{i}" for i in building_ways - set(EXPECTED_SKIPS)}
    assert osm.skipped == {"too few nodes": 1, "self-intersecting": 1, "too small": 1, "missing members": 1}
    assert not any(f'<way id="{w}"' in TEXT for w in re.findall(r'<member type="way" ref="(\d+)"', RELATIONS["318560"]))
    with pytest.raises(OsmError, match="way/275490781: footprint is self-intersecting"):
        read_osm(EXTRACT, strict=True)


def test_extract_area_matches_shapely_on_projected_nodes():
    osm = read_osm(EXTRACT)
    lat0, lon0 = osm.origin_latlon
    assert (lat0, lon0) == pytest.approx((48.136, 10.0695))  # the <bounds> centre
    r = 6371008.8
    total = 0.0
    for osm_id, b in zip(osm.ids, osm.buildings):
        refs = re.findall(r'<nd ref="(\d+)"', WAYS[osm_id.split("/")[1]])
        lat, lon = np.array([NODES[n] for n in refs]).T
        xy = np.column_stack([r * math.cos(math.radians(lat0)) * np.radians(lon - lon0), r * np.radians(lat - lat0)])
        assert b.area_m2 == pytest.approx(Polygon(xy).area, rel=1e-9)
        assert Polygon(b.footprint).exterior.is_ccw
        total += Polygon(xy).area
    assert osm.total_area_m2 == pytest.approx(total, rel=1e-9)
    assert 2000 < total < 4000 and all(5 < b.area_m2 < 500 for b in osm.buildings)  # detached houses, garages
    x0, x1, y0, y1 = osm.bounds  # 0.003 deg of longitude x 0.002 deg of latitude at 48.136 N
    assert (x1 - x0, y1 - y0) == pytest.approx((222.6, 222.4), abs=0.1)


def test_extract_heights_come_from_levels_else_default():
    osm = read_osm(EXTRACT, level_height=3.5, default_levels=2)
    height = dict(zip(osm.ids, (b.height for b in osm.buildings)))
    assert 'k="building:levels" v="2"' in WAYS["275490754"] and 'k="height"' not in TEXT
    assert height["way/275490754"] == pytest.approx(7.0)  # 2 levels x 3.5 m
    assert height["way/275436099"] == pytest.approx(7.0)  # no tags: 2 default levels x 3.5 m
    with_levels = sum("building:levels" in WAYS[i.split("/")[1]] for i in osm.ids)
    assert (osm.n_from_levels, osm.n_default_height, osm.n_from_height_tag) == (with_levels, 30 - with_levels, 0)
    assert with_levels == 8


def test_bz2_reads_the_same(tmp_path):
    packed = tmp_path / "munich-small.osm.bz2"
    packed.write_bytes(bz2.compress(EXTRACT.read_bytes()))
    plain, zipped = read_osm(EXTRACT), read_osm(packed)
    assert zipped.ids == plain.ids and zipped.skipped == plain.skipped
    assert all(
        np.array_equal(a.footprint, b.footprint) and a.height == b.height
        for a, b in zip(plain.buildings, zipped.buildings)
    )


def test_osm_city_features_match_rasterised_buildings():
    city = osm_city(EXTRACT)
    assert (city.name, city.source, city.meta["file"]) == ("munich_small", "osm", "munich-small.osm")
    assert city.meta["n_buildings"] == 30 and city.meta["origin_latlon"] == pytest.approx([48.136, 10.0695])
    w = city.window
    x0, x1, y0, y1 = read_osm(EXTRACT).bounds
    assert (w.x0, w.y0, w.width, w.height, w.shape) == (x0, y0, 225.0, 225.0, (45, 45))
    heights, _ = rasterise(city.buildings, w)
    np.testing.assert_array_equal(city.heights, heights)
    f = city.features()
    # derived from the map: 2 stations (the paper's density on 0.05 km2, at least 2), 9 m + 20 m -> 40 m (the floor)
    assert f == measure_features(heights, w.cell_size, 2, 40.0)
    assert city.meta["derived"] == ["altitude", "n_stations"]
    assert 0 < f.coverage < 1 and f.mean_height > 0 and f.max_height == pytest.approx(9.0)
    assert (city.launch_area, city.target_area) == default_areas(w)
    given = osm_city(EXTRACT, altitude=60, n_stations=3)
    assert (given.altitude, len(given.stations), given.meta["derived"]) == (60.0, 3, [])


def test_default_areas_keep_the_paper_layout_and_shrink_on_small_windows():
    launch, target = default_areas(Window(0, 0, 960, 630))
    assert (launch.cx, launch.cy, launch.width, target.cx, target.cy, target.width) == (150, 150, 200, 700, 380, 400)
    for w, h in [(225, 225), (500, 300), (960, 400), (300, 2000)]:
        extent = (10.0, 10.0 + w, -5.0, -5.0 + h)
        launch, target = default_areas(Window(10.0, -5.0, w, h))
        assert launch.width / 200 == pytest.approx(target.width / 400)  # one scale factor
        assert launch.hi[0] <= target.lo[0] or launch.hi[1] <= target.lo[1]  # disjoint
        launch.check_within("launch", extent)
        target.check_within("target", extent)
        assert launch.cx < target.cx and launch.cy < target.cy  # south-west to north-east


# hand-made files -------------------------------------------------------------------------
def osm_file(tmp_path, ways, relations="", name="city.osm"):
    """An OSM file of ways (tags, [(x, y) m, ...]) about (48 N, 11 E); rings are closed unless tags
    has ``_open``, and vertices at the same point share one node."""
    node_ids: dict = {}
    way_xml = []
    for wid, (tags, ring) in enumerate(ways, start=1):
        refs = [node_ids.setdefault(xy, len(node_ids) + 1) for xy in ring]
        refs += [] if tags.pop("_open", False) else refs[:1]
        body = "".join(f'<nd ref="{r}"/>' for r in refs) + "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items())
        way_xml.append(f'<way id="{wid}">{body}</way>')
    nodes = [
        f'<node id="{i}" lat="{48 + y / 111195.0:.9f}" lon="{11 + x / 74403.0:.9f}"/>' for (x, y), i in node_ids.items()
    ]
    path = tmp_path / name
    path.write_text(f"<?xml version='1.0'?><osm version='0.6'>{''.join(nodes + way_xml)}{relations}</osm>")
    return path


SQUARE = [(0, 0), (10, 0), (10, 10), (0, 10)]


@pytest.mark.parametrize(
    "value, metres",
    [
        ("12", 12),
        ("12.5", 12.5),
        ("12 m", 12),
        ("12m", 12),
        ("12,5", 12.5),
        ("40'", 12.192),
        ("40 ft", 12.192),
        ("40'6\"", 12.3444),
        ("tall", None),
        ("0", None),
        ("12-15", None),
        ("", None),
    ],
)
def test_parse_height(value, metres):
    assert parse_height(value) == (None if metres is None else pytest.approx(metres))


def test_height_tags_levels_and_fallbacks(tmp_path):
    tagged = [
        {"building": "yes", "height": "12,5"},
        {"building": "yes", "building:levels": "4", "roof:levels": "1"},
        {"building": "house", "height": "tall", "building:levels": "2"},
        {"building": "yes", "height": "n/a"},
        {"building": "no"},
        {"highway": "residential"},
    ]
    osm = read_osm(osm_file(tmp_path, [(t, [(x + 20 * i, y) for x, y in SQUARE]) for i, t in enumerate(tagged)]))
    assert [b.height for b in osm.buildings] == pytest.approx([12.5, 15.0, 6.0, 9.0])
    assert (osm.n_from_height_tag, osm.n_from_levels, osm.n_default_height, osm.n_bad_height_tag) == (1, 2, 1, 2)
    assert [b.area_m2 for b in osm.buildings] == pytest.approx([100.0] * 4, rel=1e-3)


def test_multipolygon_outer_ring_joined_from_open_ways(tmp_path):
    pieces = [
        ({"_open": True}, [(0, 0), (10, 0), (10, 10)]),
        ({"_open": True}, [(0, 0), (0, 10), (10, 10)]),
        ({"building": "no"}, [(4, 4), (6, 4), (6, 6)]),
    ]  # way 2 runs the other way round; way 3: a courtyard
    members = "".join(f'<member type="way" ref="{w}" role="{r}"/>' for w, r in [(1, "outer"), (2, ""), (3, "inner")])
    path = osm_file(
        tmp_path,
        pieces,
        f'<relation id="7">{members}<tag k="type" v="multipolygon"/>'
        '<tag k="building" v="yes"/><tag k="height" v="20 m"/></relation>',
    )
    osm = read_osm(path)
    assert osm.ids == ["relation/7"] and osm.buildings[0].height == 20.0
    assert osm.buildings[0].area_m2 == pytest.approx(100.0, rel=1e-3)  # inner ring ignored: courtyard filled


def test_bow_tie_skipped_by_default_and_raises_when_strict(tmp_path):
    bow_tie, line = [(20, 0), (30, 10), (30, 0), (20, 10)], [(40, 0), (45, 0), (50, 0)]
    path = osm_file(tmp_path, [({"building": "yes"}, ring) for ring in (SQUARE, bow_tie, line)])
    osm = read_osm(path)
    assert len(osm.buildings) == 1 and osm.skipped == {"self-intersecting": 1, "zero area": 1}
    with pytest.raises(OsmError, match=r"city\.osm: way/2: footprint is self-intersecting"):
        read_osm(path, strict=True)


def one_line_error(path, match):
    with pytest.raises(OsmError, match=match) as err:
        read_osm(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    assert isinstance(err.value, CityError) and isinstance(err.value, ValueError)


def test_malformed_files_raise_one_clear_line(tmp_path):
    truncated = tmp_path / "truncated.osm"
    truncated.write_text(TEXT[: len(TEXT) // 2])
    one_line_error(truncated, "not well-formed XML")
    not_osm = tmp_path / "track.osm"
    not_osm.write_text("<?xml version='1.0'?><gpx><trk/></gpx>")
    one_line_error(not_osm, "root element is <gpx>, not <osm>")
    garbage = tmp_path / "garbage.osm.bz2"
    garbage.write_bytes(b"BZh91AY&SY this is not bzip2")
    one_line_error(garbage, "corrupt bz2")
    cut = tmp_path / "cut.osm.bz2"
    cut.write_bytes(bz2.compress(TEXT.encode())[:2000])
    one_line_error(cut, "corrupt bz2")
    one_line_error(tmp_path / "absent.osm", "cannot be read")
    one_line_error(osm_file(tmp_path, [({"highway": "service"}, SQUARE)], name="roads.osm"), "holds no buildings")
    one_line_error(osm_file(tmp_path, [({"building": "yes"}, SQUARE[:2])], name="bad.osm"), "none of its buildings")
