"""The ultralytics detect backend, on random-weight models built offline from model yamls.

Random weights give meaningless boxes, but with ``conf: 0.0`` they give boxes, which is what
the plumbing (batching, merging, ids, schema, problems) needs.
"""

from __future__ import annotations

import os
import tempfile

# Before ultralytics is imported anywhere: keep its settings file out of ~/.config.
os.environ.setdefault("YOLO_CONFIG_DIR", tempfile.mkdtemp(prefix="gala-yolo-cfg-"))
os.environ["YOLO_OFFLINE"] = "true"
os.environ.setdefault("YOLO_AUTOINSTALL", "false")

import numpy as np
import pyarrow as pa
import pytest
from PIL import Image

from gala_core.data.schema import OBJECTS
from gala_core.errors import ConfigError
from gala_core.scene.detect import ultralytics_backend as ub
from gala_core.scene.detect.ultralytics_backend import detect_samples, merge_detections

COLUMNS = [f.name for f in OBJECTS]


def cfg(**over):
    base = {"backend": "ultralytics", "weights": "yolov8n.yaml", "conf": 0.0, "iou": 0.7,
            "imgsz": 64, "batch_size": 4, "device": "cpu", "max_det": 20, "merge_iou": 0.5,
            "filter_to_classes": False}
    base.update(over)
    return base


def frame(dirpath, name, seed, size=(64, 64)):
    rng = np.random.RandomState(seed)
    path = dirpath / name
    Image.fromarray((rng.rand(size[1], size[0], 3) * 255).astype("uint8")).save(path)
    return str(path)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    d = tmp_path_factory.mktemp("frames")
    return [frame(d, f"f{k}.png", k) for k in range(3)] + [frame(d, "wide.png", 9, (96, 48))]


@pytest.fixture(scope="module")
def named_pt(tmp_path_factory):
    """A closed-vocabulary yolov8n .pt (random weights) whose first names are BDDL labels."""
    import torch
    from ultralytics import YOLO

    torch.manual_seed(0)  # random weights, but the same ones on every run
    model = YOLO("yolov8n.yaml")
    names = {i: f"thing{i}" for i in range(80)}
    names.update({0: "cookie", 1: "Basket", 2: "dining_table"})
    model.model.names = names
    path = tmp_path_factory.mktemp("weights") / "named.pt"
    model.save(str(path))
    return str(path)


@pytest.fixture(scope="module")
def world_pt(tmp_path_factory):
    """A YOLO-World .pt as a user exports it after set_classes: saved text features + names."""
    import torch
    from ultralytics import YOLO

    model = YOLO("yolov8s-worldv2.yaml")
    gen = torch.Generator().manual_seed(0)
    model.model.txt_feats = torch.randn(1, 3, 512, generator=gen)
    model.model.model[-1].nc = 3
    model.model.names = ["basket", "cookie", "table"]
    path = tmp_path_factory.mktemp("weights") / "world.pt"
    model.save(str(path))
    return str(path)


def table(rows):
    return pa.Table.from_pylist(rows, schema=OBJECTS)


# ----------------------------------------------------------------------------- plumbing


def test_rows_match_schema_and_box_centres(frames):
    rows, problems = detect_samples([{"sample_id": "s0", "frames": frames[:2]}],
                                    [["cookie"]], cfg(), progress=False)
    assert rows, "random weights at conf 0 should still give boxes"
    assert problems == {"s0": []}
    t = table(rows)
    assert t.num_rows == len(rows)
    for r in rows:
        assert list(r) == COLUMNS
        assert r["sample_id"] == "s0" and r["backend"] == "ultralytics"
        assert r["category"] is None and r["attributes"] == []
        assert r["frame"] in frames[:2]
        x1, y1, x2, y2 = r["bbox"]
        assert len(r["bbox"]) == 4 and x1 <= x2 and y1 <= y2
        assert -1 <= x1 and x2 <= 65 and -1 <= y1 and y2 <= 65  # image (pixel) coordinates
        assert r["x"] == pytest.approx((x1 + x2) / 2) and r["y"] == pytest.approx((y1 + y2) / 2)
        assert 0.0 <= r["score"] <= 1.0
    ids = [r["object_id"] for r in rows]
    assert len(set(ids)) == len(ids)
    # order: label, then score descending; ids are <label>#1, #2, ... per label
    keys = [(r["label"], -r["score"]) for r in rows]
    assert keys == sorted(keys)
    for label in {r["label"] for r in rows}:
        mine = [r["object_id"] for r in rows if r["label"] == label]
        assert mine == [f"{label}#{k}" for k in range(1, len(mine) + 1)]


def test_boxes_in_original_coordinates_for_non_square_frame(frames):
    rows, _ = detect_samples([{"sample_id": "w", "frames": [frames[3]]}], [[]],
                             cfg(), progress=False)
    assert rows
    assert max(r["bbox"][2] for r in rows) > 64  # 96 px wide frame, not the 64 px letterbox
    assert all(r["bbox"][3] <= 49 for r in rows)


def test_same_frame_twice_merges_to_one_frame_result(frames):
    # batch_size 1: random weights give many tied scores, and ultralytics breaks ties
    # differently for different batch shapes; here only the cross-frame merge is under test.
    one, _ = detect_samples([{"sample_id": "a", "frames": [frames[0]]}], [[]],
                            cfg(batch_size=1), progress=False)
    two, _ = detect_samples([{"sample_id": "a", "frames": [frames[0], frames[0]]}], [[]],
                            cfg(batch_size=1), progress=False)
    assert one
    assert [(r["object_id"], r["frame"]) for r in two] == [(r["object_id"], r["frame"])
                                                          for r in one]
    for a, b in zip(one, two):
        assert a["bbox"] == pytest.approx(b["bbox"], abs=1e-3)
        assert a["score"] == pytest.approx(b["score"], rel=1e-4)


def test_deterministic_and_batch_spanning_samples(frames):
    samples = [{"sample_id": "s1", "frames": frames[:3]}, {"sample_id": "s2", "frames": frames[1:]}]
    first = detect_samples(samples, [[], []], cfg(batch_size=2), progress=False)
    second = detect_samples(samples, [[], []], cfg(batch_size=2), progress=False)
    assert first == second
    rows, problems = first
    assert problems == {"s1": [], "s2": []}
    assert [r["sample_id"] for r in rows] == sorted(r["sample_id"] for r in rows)
    assert {r["sample_id"] for r in rows} == {"s1", "s2"}


def test_corrupt_and_missing_frames_are_problems_not_failures(frames, tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n this is not an image")
    missing = str(tmp_path / "missing.png")
    samples = [{"sample_id": "s", "frames": [str(bad), frames[0], missing]},
               {"sample_id": "t", "frames": [frames[1]]}]
    rows, problems = detect_samples(samples, [[], []], cfg(batch_size=8), progress=False)
    assert len(problems["s"]) == 2
    assert problems["s"][0].startswith(f"frame {bad}: unreadable (")
    assert problems["s"][1].startswith(f"frame {missing}: unreadable (")
    assert problems["t"] == []
    assert {r["frame"] for r in rows if r["sample_id"] == "s"} == {frames[0]}
    assert any(r["sample_id"] == "t" for r in rows)


def test_no_frames_gives_no_objects_and_a_problem(frames):
    rows, problems = detect_samples(
        [{"sample_id": "empty", "frames": []}, {"sample_id": "full", "frames": [frames[0]]}],
        [["cookie"], []], cfg(), progress=False)
    assert problems["empty"] == ["no frames"]
    assert not [r for r in rows if r["sample_id"] == "empty"]
    assert [r for r in rows if r["sample_id"] == "full"]


# ----------------------------------------------------------------------------- vocabulary


def test_closed_vocabulary_filter_maps_names_to_sample_classes(frames, named_pt):
    samples = [{"sample_id": "s", "frames": frames[:2]}]
    all_rows, _ = detect_samples(samples, [["cookie", "basket", "table", "dining table"]],
                                 cfg(weights=named_pt), progress=False)
    unfiltered = [r["label"] for r in all_rows]
    assert unfiltered, "a random model at conf 0 predicts something"
    # keep one predicted label: exactly its detections survive the filter
    keep = sorted(set(unfiltered))[0]
    rows, problems = detect_samples(samples, [[keep.replace("_", " ")]],
                                    cfg(weights=named_pt, filter_to_classes=True),
                                    progress=False)
    assert problems == {"s": []}
    assert {r["label"] for r in rows} == {keep.replace("_", " ")}
    assert len(rows) == unfiltered.count(keep)
    # model names 'Basket' / 'dining_table' are reported with the sample's spelling
    rows, _ = detect_samples(samples, [["cookie", "basket", "dining table"]],
                             cfg(weights=named_pt, filter_to_classes=True), progress=False)
    assert {r["label"] for r in rows} <= {"cookie", "basket", "dining table"}
    assert "Basket" not in unfiltered and "dining_table" not in unfiltered
    none, problems = detect_samples(samples, [["sofa"]],
                                    cfg(weights=named_pt, filter_to_classes=True),
                                    progress=False)
    assert none == []
    assert "none of the sample's 1 classes is in the model's vocabulary" in problems["s"][0]


def test_world_pt_with_saved_classes_needs_no_text_encoder(frames, world_pt, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("set_classes must not be called when the .pt has the classes")

    from ultralytics.nn.tasks import WorldModel

    monkeypatch.setattr(WorldModel, "set_classes", boom)
    rows, problems = detect_samples([{"sample_id": "s", "frames": frames[:2]}],
                                    [["cookie", "table"]],
                                    cfg(weights=world_pt, filter_to_classes=True),
                                    progress=False)
    assert problems == {"s": []}
    assert rows and {r["label"] for r in rows} <= {"cookie", "table"}
    table(rows)


def test_world_new_classes_without_clip_fall_back_with_problem(frames, monkeypatch):
    monkeypatch.setattr(ub, "text_encoder_unavailable", lambda: "the 'clip' package is not "
                        "installed")
    samples = [{"sample_id": "a", "frames": [frames[0]]}, {"sample_id": "b", "frames": [frames[1]]}]
    rows, problems = detect_samples(samples, [["cookie", "basket"], []],
                                    cfg(weights="yolov8s-worldv2.yaml"), progress=False)
    assert len(problems["a"]) == 1
    assert "cannot be embedded offline (the 'clip' package is not installed): basket, cookie" \
        in problems["a"][0]
    assert problems["b"] == []
    assert {r["sample_id"] for r in rows} == {"a", "b"}  # saved (COCO-index) vocabulary used


def test_text_encoder_check_is_offline_safe():
    reason = ub.text_encoder_unavailable()
    assert reason is None or "clip" in reason.lower()


def test_merge_policy_unit():
    def det(label, score, box, j=0):
        return {"label": label, "score": score, "bbox": box, "frame": f"f{j}", "frame_index": j}

    dets = [det("cup", 0.5, [0, 0, 10, 10], 1), det("cup", 0.9, [1, 1, 10, 10], 0),
            det("cup", 0.4, [50, 50, 60, 60]), det("bowl", 0.3, [0, 0, 10, 10])]
    kept = merge_detections(dets, 0.5)
    assert [(d["label"], d["score"]) for d in kept] == [("bowl", 0.3), ("cup", 0.9), ("cup", 0.4)]
    assert [d["label"] for d in merge_detections(dets, 0.0)] == ["bowl", "cup"]
    assert len(merge_detections(dets, 1.0)) == 4


# ----------------------------------------------------------------------------- config errors


def test_missing_weights_is_config_error_naming_path(frames, tmp_path):
    path = str(tmp_path / "nope" / "yolov8s-worldv2.pt")
    with pytest.raises(ConfigError) as err:
        detect_samples([{"sample_id": "s", "frames": frames[:1]}], [[]], cfg(weights=path),
                       progress=False)
    assert path in str(err.value) and "detect.weights" in str(err.value)
    assert not os.path.exists(path)


def test_corrupt_weights_and_unknown_yaml_are_config_errors(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    for weights in (str(bad), "no-such-model.yaml", "model.onnx"):
        with pytest.raises(ConfigError, match="detect.weights"):
            detect_samples([], [], cfg(weights=weights), progress=False)


@pytest.mark.parametrize("key, value, message", [
    ("conf", 1.5, "detect.conf"), ("conf", "high", "detect.conf"), ("iou", -0.1, "detect.iou"),
    ("imgsz", 50, "detect.imgsz"), ("batch_size", 0, "detect.batch_size"),
    ("max_det", 2.5, "detect.max_det"), ("merge_iou", None, "detect.merge_iou"),
    ("device", True, "detect.device"), ("filter_to_classes", "yes", "detect.filter_to_classes"),
])
def test_bad_values_name_the_key(key, value, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        ub.validate_config(cfg(**{key: value}))


def test_missing_key_named():
    c = cfg()
    del c["merge_iou"]
    with pytest.raises(ConfigError, match=r"missing parameter 'detect\.merge_iou'"):
        ub.validate_config(c)
    c = cfg()
    del c["filter_to_classes"]
    assert ub.validate_config(c).filter_to_classes is True


def test_mismatched_classes_length():
    with pytest.raises(ValueError):
        detect_samples([{"sample_id": "s", "frames": []}], [], cfg(), progress=False)


def test_yaml_model_is_seeded_without_touching_global_rng(frames):
    import torch

    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    detect_samples([{"sample_id": "s", "frames": frames[:1]}], [[]], cfg(), progress=False)
    assert torch.equal(torch.rand(3), expected)


def test_settings_file_stays_out_of_home_config():
    from ultralytics.utils import SETTINGS

    assert str(SETTINGS.file).startswith(os.environ["YOLO_CONFIG_DIR"])
