"""The render stage on a tiny fixture: pictures, index page, labels, flags, cap, determinism."""

from __future__ import annotations

import random
import subprocess
import sys

import pytest
from PIL import Image

from gala_core.data import schema
from gala_core.data.io import write_table
from gala_core.errors import ConfigError
from gala_core.pipeline.render import figure_sample, pick_samples, render
from tests.support.paths import REPO_ROOT

SAMPLE_IDS = ["h/act_a/1/sample_0", "h/act_b/0/sample_0", "h/act_c/1/sample_0"]


def _sample(sid: str, frames: list[str]) -> dict:
    row = {name: None for name in schema.SAMPLES.names}
    row.update(sample_id=sid, split="train", split_source="activities.txt", scene="s",
               activity=sid.split("/")[1], variant="counterfactual", variant_index=1,
               task="Wash the mugs.\nAnswer with a plan.", frames=frames, gold_1=[], gold_2=[],
               gpt4v_plan=[], gemini_plan=[], bddl="", bddl_ok=True, sources=["annotation"],
               warnings=[], problems=[])
    return row


def _obj(sid: str, oid: str, x: float, y: float, attrs: list[str], bbox=None) -> dict:
    return {"sample_id": sid, "object_id": oid, "label": oid.split(".")[0], "category": None,
            "attributes": attrs, "frame": None, "bbox": bbox, "x": x, "y": y, "score": 1.0,
            "backend": "scene_graph"}


@pytest.fixture()
def fixture(tmp_path):
    root = tmp_path / "root"
    (root / "f").mkdir(parents=True)
    Image.new("RGB", (64, 48), (200, 220, 240)).save(root / "f" / "0.png")
    ids = SAMPLE_IDS
    write_table([_sample(ids[0], ["f/0.png"]), _sample(ids[1], []), _sample(ids[2], [])],
                tmp_path / "samples.parquet", schema.SAMPLES)
    objects, edges, areas, scores = [], [], [], []
    for sid in ids:
        objects += [_obj(sid, "mug.n.01_1", 0.0, 0.0, ["stained", "ontop sink.n.01_1"],
                         bbox=[2.0, 2.0, 20.0, 20.0]),
                    _obj(sid, "sink.n.01_1", 0.5, 0.2, ["inroom kitchen"]),
                    _obj(sid, "bed.n.01_1", 9.0, 3.0, ["inroom bedroom"])]
        edges += [{"sample_id": sid, "hyperedge_id": f"{sid}#e0", "cluster": 0, "size": 2,
                   "centroid_x": 0.25, "centroid_y": 0.1,
                   "member_ids": ["mug.n.01_1", "sink.n.01_1"], "member_labels": ["mug", "sink"],
                   "is_noise": False},
                  {"sample_id": sid, "hyperedge_id": f"{sid}#e1", "cluster": -1, "size": 1,
                   "centroid_x": 9.0, "centroid_y": 3.0, "member_ids": ["bed.n.01_1"],
                   "member_labels": ["bed"], "is_noise": True}]
        areas.append({"sample_id": sid, "hyperedge_id": f"{sid}#e0", "area_label": "wash zone",
                      "confidence": 0.9, "backend": "embedding", "prompt": None,
                      "raw_output": None, "problem": None})
        scores += [{"sample_id": sid, "object_id": "mug.n.01_1", "attribute": "stained",
                    "r": 0.93, "backend": "embedding", "problem": None},
                   {"sample_id": sid, "object_id": "sink.n.01_1", "attribute": "inroom kitchen",
                    "r": 0.05, "backend": "embedding", "problem": None}]
    write_table(objects, tmp_path / "objects.parquet", schema.OBJECTS)
    write_table(edges, tmp_path / "hyperedges.parquet", schema.HYPEREDGES)
    write_table(areas, tmp_path / "areas.parquet", schema.AREAS)
    write_table(scores, tmp_path / "attribute_scores.parquet", schema.ATTRIBUTE_SCORES)
    params = {"render": {"max_samples": 2, "cf_threshold": 0.5, "dpi": 40,
                         "figure_split": "train", "figure_seed": 0},
              "dataset": {"root": str(root)}}
    return tmp_path, params


def _run(tmp_path, params, out, **extra):
    return render(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
                  tmp_path / "hyperedges.parquet", out, progress=False, **extra)


def test_render_draws_capped_pictures_with_labels_and_flags(fixture):
    tmp_path, params = fixture
    out = tmp_path / "render"
    stats = _run(tmp_path, params, out, areas_path=tmp_path / "areas.parquet",
                 attribute_scores_path=tmp_path / "attribute_scores.parquet")
    pngs = sorted(p for p in out.glob("*.png") if p.name != "figure.png")
    assert stats["rendered"] == 2 == len(pngs)  # max_samples caps the 3 samples
    assert stats["with_frame"] == 1
    page = (out / "index.html").read_text()
    assert page.count("<figure>") == 2 and all(p.name in page for p in pngs)
    assert "wash zone" in page and "mug.n.01_1 stained" in page
    assert "inroom kitchen" not in page  # r = 0.05 is below the threshold
    with_frame, without = (Image.open(p) for p in pngs)
    assert with_frame.size[0] > without.size[0]  # frame panel beside the hypergraph
    assert b"matplotlib" not in pngs[0].read_bytes()  # no Software chunk: stable bytes
    # figure.png: the seeded draw over the split's counterfactual ids, drawn like the others
    assert stats["figure"] == random.Random(0).choice(sorted(SAMPLE_IDS)) == SAMPLE_IDS[1]
    assert (out / "figure.png").read_bytes() == pngs[1].read_bytes()  # the same drawing


def test_render_is_deterministic_and_works_without_semantics(fixture):
    tmp_path, params = fixture
    _run(tmp_path, params, tmp_path / "a")
    _run(tmp_path, params, tmp_path / "b")
    a = {p.name: p.read_bytes() for p in (tmp_path / "a").iterdir()}
    b = {p.name: p.read_bytes() for p in (tmp_path / "b").iterdir()}
    assert a == b and len(a) == 4 and "figure.png" in a
    assert "no area labels" in a["index.html"].decode()
    params["render"]["max_samples"] = 1  # rerun with a smaller cap leaves no stale picture
    _run(tmp_path, params, tmp_path / "a")
    assert len(list((tmp_path / "a").glob("*.png"))) == 2  # one picture and figure.png


def test_render_rejects_bad_params(fixture):
    tmp_path, params = fixture
    params["render"]["max_samples"] = 0
    with pytest.raises(ConfigError, match="max_samples"):
        _run(tmp_path, params, tmp_path / "x")


def test_figure_sample_is_a_seeded_draw_over_the_split():
    rows = [{"sample_id": f"s{i}", "split": "val" if i < 6 else "train",
             "variant": "counterfactual" if i % 2 else "normal"} for i in range(8)]
    picks = {figure_sample(rows, "val", seed) for seed in range(20)}
    assert picks == {"s1", "s3", "s5"}  # only val's counterfactual instances
    assert figure_sample(rows, "val", 3) == random.Random(3).choice(["s1", "s3", "s5"])
    normal_only = [dict(r, variant="normal") for r in rows]
    assert figure_sample(normal_only, "val", 0) in {f"s{i}" for i in range(6)}
    assert figure_sample(rows, "test", 0) is None


def test_pick_samples_spreads_evenly():
    ids = [f"s{i:02d}" for i in range(10)]
    assert pick_samples(ids, 3) == ["s00", "s03", "s06"]
    assert pick_samples(ids, 20) == ids


def test_render_stage_script_reports_missing_input_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, str(REPO_ROOT / "stages" / "render.py"),
                           "--benchmark", "demo", "--samples",
                           str(tmp_path / "none.parquet"), "--out", str(tmp_path / "r")],
                          cwd=REPO_ROOT, capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "artifact not found" in proc.stderr


def _crowded_view(n: int = 24, spread: float = 0.3):
    from gala_core.scene.render import SampleView

    sid = "h/crowded/1/sample_0"
    objs = []
    for i in range(n):
        attrs = ["frozen", "ontop countertop.n.01_1"] if i % 5 == 0 else ["not open"]
        objs.append(_obj(sid, f"long_object_name_{i}.n.01_1", spread * (i % 6),
                         spread * (i // 6), attrs))
    edges = [{"sample_id": sid, "hyperedge_id": f"{sid}#e0", "cluster": 0, "size": n,
              "centroid_x": spread * 2.5, "centroid_y": spread * 1.5,
              "member_ids": [o["object_id"] for o in objs],
              "member_labels": [o["label"] for o in objs], "is_noise": False}]
    flags = {o["object_id"]: [("frozen", 0.85)] for o in objs if "frozen" in o["attributes"]}
    return SampleView(sid, "counterfactual", "val", "Put the things away.\nAnswer.", objs, edges,
                      {f"{sid}#e0": "kitchen area"}, flags, None,
                      twist="the long object name 0 is frozen: thaw it first")


@pytest.mark.parametrize("spread", [0.05, 0.3, 3.0])
def test_rendered_texts_never_overlap(spread):
    """Every visible text's box, measured by matplotlib's renderer, overlaps no other."""
    from gala_core.scene.render import draw_sample, text_boxes

    fig = draw_sample(_crowded_view(spread=spread), None, dpi=60)
    boxes = text_boxes(fig)
    assert len(boxes) >= 24 + 4  # at least the side list and the header
    for i, (ta, a) in enumerate(boxes):
        for tb, b in boxes[i + 1:]:
            overlap = a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
            assert not overlap, (ta, a, tb, b)
    texts = [t for t, _ in boxes]
    assert any("counterfactual twist: the long object name 0 is frozen" in t for t in texts)
    assert any(t.startswith("G_k flags: long_object_name_0 (frozen)") for t in texts)
    if spread >= 3.0:  # room enough: every object is named on the drawing itself
        on_drawing = [t for t in texts if t.startswith("long_object_name")]
        assert len(on_drawing) == 24
