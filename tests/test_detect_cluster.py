"""detect (scene-graph backend, layout) and cluster (DBSCAN hyperedges)."""

from __future__ import annotations

import glob
import math
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest

from gala_core.data.bddl import load_problem, parse_problem
from gala_core.data.schema import HYPEREDGES, INCIDENCE, OBJECTS
from gala_core.errors import BddlError, ConfigError
from gala_core.scene.detect import check_backend
from gala_core.scene.detect.scene_graph import object_rows
from gala_core.scene.hypergraph import ClusterParams, build_hyperedges, incidence_matrix
from gala_core.scene.layout import layout
from tests.support.conf import cluster_params, layout_params
from tests.support.paths import REPO_ROOT

GIFT_CF = "bddl/activity_definitions/assembling_gift_baskets/problem1.bddl"


def test_every_object_once_on_all_problems(actplan_root):
    files = sorted(glob.glob(str(actplan_root / "bddl/activity_definitions/*/problem*.bddl")))
    malformed = []
    for f in files:
        try:
            p = load_problem(f)
        except BddlError:
            malformed.append(f)
            continue
        rows = object_rows("s", p, layout_params())
        ids = [r["object_id"] for r in rows]
        expected = [n for n, c in p.objects.items() if c not in ("agent.n.01", "floor.n.01")]
        assert ids == expected, f
        pa.Table.from_pylist(rows, schema=OBJECTS)  # schema-valid
        xy = {(round(r["x"], 6), round(r["y"], 6)) for r in rows}
        assert len(xy) == len(rows), f"{f}: two objects share a position"
    # the check must run on (nearly) every problem: a parser regression that rejects many
    # files would otherwise pass silently
    assert len(files) >= 100 and len(malformed) <= 0.05 * len(files), malformed


def test_burnt_cookies_and_relations(actplan_root):
    rows = object_rows("s", load_problem(actplan_root / GIFT_CF), layout_params())
    burnt = sorted(r["object_id"] for r in rows if "burnt" in r["attributes"])
    assert burnt == ["cookie.n.01_1", "cookie.n.01_2"]
    cookie = next(r for r in rows if r["object_id"] == "cookie.n.01_1")
    assert cookie["label"] == "cookie" and "ontop table.n.02_1" in cookie["attributes"]
    assert not any(r["label"] in ("agent", "floor") for r in rows)


def test_layout_keeps_supported_objects_near_their_support(actplan_root):
    p = load_problem(actplan_root / GIFT_CF)
    params = layout_params()
    pos = layout(p, params)
    assert pos == layout(p, params)  # deterministic
    d = lambda a, b: math.dist(pos[a], pos[b])  # noqa: E731
    assert d("cookie.n.01_1", "table.n.02_1") == pytest.approx(params.object_radius)
    assert d("cookie.n.01_1", "cheese.n.01_1") > 2 * params.object_radius
    wider = layout(p, layout_params(furniture_spacing=6.0))
    assert math.dist(wider["table.n.02_1"], wider["table.n.02_2"]) > d("table.n.02_1", "table.n.02_2")


def test_rooms_are_apart():
    text = """(define (problem r) (:domain igibson)
      (:objects sink.n.01_1 - sink.n.01 bed.n.01_1 - bed.n.01 cup.n.01_1 - cup.n.01)
      (:init (inroom sink.n.01_1 kitchen) (inroom bed.n.01_1 bedroom) (ontop cup.n.01_1 bed.n.01_1))
      (:goal (ontop ?cup.n.01_1 ?sink.n.01_1)))"""
    params = layout_params(room_gap=10.0)
    pos = layout(parse_problem(text), params)
    assert math.dist(pos["sink.n.01_1"], pos["bed.n.01_1"]) >= params.room_gap
    assert math.dist(pos["cup.n.01_1"], pos["bed.n.01_1"]) == pytest.approx(params.object_radius)


def test_unknown_backend_is_a_clear_config_error():
    with pytest.raises(ConfigError, match="unknown detect.backend 'yolo9'.*scene_graph"):
        check_backend("yolo9")


def _objs(points):
    return [{"object_id": f"o{i}", "label": f"l{i}", "x": x, "y": y}
            for i, (x, y) in enumerate(points)]


def test_dbscan_clusters_and_noise_policies():
    objs = _objs([(0, 0), (0.5, 0), (10, 10), (10.4, 10), (3, 3)])
    edges, inc = build_hyperedges("s", objs, cluster_params(eps=1.0, min_samples=2))
    assert [e["member_ids"] for e in edges] == [["o0", "o1"], ["o2", "o3"], ["o4"]]
    assert [e["is_noise"] for e in edges] == [False, False, True]
    assert edges[0]["centroid_x"] == pytest.approx(0.25)
    pa.Table.from_pylist(edges, schema=HYPEREDGES)
    pa.Table.from_pylist(inc, schema=INCIDENCE)
    H = incidence_matrix([o["object_id"] for o in objs], [e["hyperedge_id"] for e in edges], inc)
    assert H.shape == (5, 3) and (H.sum(axis=1) == 1).all()
    near, _ = build_hyperedges("s", objs, cluster_params(eps=1.0, min_samples=2, noise="nearest"))
    assert [e["member_ids"] for e in near] == [["o0", "o1", "o4"], ["o2", "o3"]]
    big, _ = build_hyperedges("s", objs, cluster_params(eps=20.0, min_samples=2))
    assert len(big) == 1 and big[0]["size"] == 5
    one, _ = build_hyperedges("s", objs, cluster_params(eps=1.0, min_samples=3))
    assert all(e["is_noise"] for e in one) and len(one) == 5


def test_cluster_ids_do_not_depend_on_input_scale():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 10, size=(40, 2))
    a, _ = build_hyperedges("s", _objs(pts), cluster_params(eps=1.2, min_samples=2))
    b, _ = build_hyperedges("s", _objs(pts * 2), cluster_params(eps=2.4, min_samples=2))
    assert [e["member_ids"] for e in a] == [e["member_ids"] for e in b]


@pytest.mark.parametrize("bad", [dict(eps=0), dict(min_samples=0), dict(noise="drop")])
def test_bad_cluster_params(bad):
    with pytest.raises(ConfigError, match="cluster\\."):
        ClusterParams(**{**dict(eps=1.0, min_samples=2, noise="singleton"), **bad})


def test_stage_script_prints_clear_error_without_traceback(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("detect:\n  backend: yolo9\n")
    (tmp_path / "samples.parquet").write_bytes(b"")
    proc = subprocess.run([sys.executable, str(REPO_ROOT / "stages/detect.py"),
                           "--samples", "samples.parquet", "--out", "o.parquet",
                           "--report", "r.parquet"], cwd=tmp_path, capture_output=True,
                          text=True, env={"PYTHONPATH": str(REPO_ROOT), "PATH": "/usr/bin"})
    assert proc.returncode == 2
    assert "unknown detect.backend 'yolo9'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o.parquet").exists()


def test_reference_rooms_follow_supports():
    from gala_core.scene.rooms import majority_room, object_rooms

    text = """(define (problem p) (:domain igibson)
      (:objects cup.n.01_1 - cup.n.01 tray.n.01_1 - tray.n.01 table.n.02_1 - table.n.02
                ghost.n.01_1 - ghost.n.01 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
      (:init (ontop cup.n.01_1 tray.n.01_1) (ontop tray.n.01_1 table.n.02_1)
             (inroom table.n.02_1 kitchen) (inroom floor.n.01_1 kitchen)
             (onfloor agent.n.01_1 floor.n.01_1))
      (:goal (ontop cup.n.01_1 table.n.02_1)))"""
    rooms = object_rooms(parse_problem(text, source="t.bddl"))
    assert rooms["cup.n.01_1"] == "kitchen"      # cup -> tray -> table -> kitchen
    assert rooms["tray.n.01_1"] == "kitchen"
    assert rooms["ghost.n.01_1"] is None          # no chain reaches a room
    assert majority_room(["bedroom", "kitchen", "kitchen", None]) == "kitchen"
    assert majority_room(["kitchen", "bedroom"]) == "bedroom"  # tie: alphabetical
    assert majority_room([None]) is None
