"""ALFRED through the stages after cluster: area labels, the counterfactual rule, the planner."""

from __future__ import annotations

import json

import pytest

from gala_core.benchmarks.alfred.dataset import area_truth, load_instances, scene_room


@pytest.fixture(scope="module")
def alfred_rows(alfred_root):
    rows, _ = load_instances(alfred_root, step_instructions=True, progress=False)
    return rows


@pytest.fixture(scope="module")
def small(alfred_rows, tmp_path_factory):
    """Two trials per room type and split (train, val), through detect and cluster."""
    from gala_core.data import schema
    from gala_core.data.io import write_table
    from gala_core.pipeline.cluster import cluster
    from gala_core.pipeline.detect import detect

    picked, seen = [], {}
    for r in alfred_rows:
        key = (r["split"], area_truth(r))
        if seen.get(key, 0) < 2:
            seen[key] = seen.get(key, 0) + 1
            picked.append(r)
    d = tmp_path_factory.mktemp("alfred_small")
    write_table(picked, d / "samples.parquet", schema.SAMPLES)
    params = {"detect": {"backend": "scene_graph"},
              "cluster": {"eps": 0.5, "min_samples": 2, "noise": "singleton"}}
    detect(params, d / "samples.parquet", d / "objects.parquet", d / "report.parquet",
           progress=False)
    cluster(params, d / "objects.parquet", d / "hyperedges.parquet", d / "incidence.parquet",
            progress=False)
    return d, picked


@pytest.mark.parametrize("num, room", [(1, "kitchen"), (30, "kitchen"), (201, "living_room"),
                                       (230, "living_room"), (301, "bedroom"), (415, "bathroom"),
                                       (31, None), (200, None), (431, None), (501, None)])
def test_floorplan_numbering_gives_the_room(num, room):
    assert scene_room(num) == room


def test_every_trial_has_an_area_truth(alfred_rows):
    rooms = {area_truth(r) for r in alfred_rows}
    assert rooms == {"kitchen", "living_room", "bedroom", "bathroom"}


def test_area_label_reports_accuracy_per_split_against_the_floorplan(small):
    from gala_core.params import compose
    from gala_core.pipeline.area_label import area_label

    d, picked = small
    params = compose("conf", ["dataset=alfred"])
    metrics = area_label(params, d / "samples.parquet", d / "hyperedges.parquet",
                         d / "areas.parquet", d / "area.json", progress=False)
    for split in ("train", "val"):
        m = metrics[split]
        assert m["n"] > 0 and m["uncovered_rooms"] == []
        # fitted on train's objects with their FloorPlan room: well above the majority area
        assert m["accuracy"] > m["baseline_majority_area"]
    saved = json.loads((d / "area.json").read_text())
    assert saved["val"]["accuracy"] == metrics["val"]["accuracy"]


def test_counterfactual_score_sets_alfred_attributes_by_rule(small):
    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.params import compose
    from gala_core.pipeline.counterfactual_score import counterfactual_score

    d, _ = small
    params = compose("conf", ["dataset=alfred"])
    metrics = counterfactual_score(params, d / "samples.parquet", d / "objects.parquet",
                                   d / "scores.parquet", d / "cf.json", progress=False)
    scores = read_table(d / "scores.parquet", schema.ATTRIBUTE_SCORES).to_pylist()
    objects = read_table(d / "objects.parquet", schema.OBJECTS).to_pylist()
    assert len(scores) == sum(len(o["attributes"]) for o in objects) == metrics["attributes"]
    assert {r["r"] for r in scores} == {0.0} and {r["backend"] for r in scores} == {"rule"}
