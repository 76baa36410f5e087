"""ALFRED through the stages after cluster: area labels, the counterfactual rule, the planner."""

from __future__ import annotations

import json

import pytest

from gala_core.benchmarks.alfred.dataset import area_truth, load_instances, scene_room
from gala_core.params import benchmark_params, conf_section
from tests.support.conf import alfred_config

EXECUTOR = conf_section("benchmarks.alfred.executor", ["benchmark=[alfred]"])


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
    params = benchmark_params("alfred")  # conf/: scene_graph detection, ALFRED's eps 0.5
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
    from gala_core.config import select_benchmark
    from gala_core.params import compose
    from gala_core.pipeline.area_label import area_label

    d, picked = small
    params = select_benchmark(compose("conf", ["benchmark=[alfred]"]), "alfred")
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
    from gala_core.config import select_benchmark
    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.params import compose
    from gala_core.pipeline.counterfactual_score import counterfactual_score

    d, _ = small
    params = select_benchmark(compose("conf", ["benchmark=[alfred]"]), "alfred")
    metrics = counterfactual_score(params, d / "samples.parquet", d / "objects.parquet",
                                   d / "scores.parquet", d / "cf.json", progress=False)
    scores = read_table(d / "scores.parquet", schema.ATTRIBUTE_SCORES).to_pylist()
    objects = read_table(d / "objects.parquet", schema.OBJECTS).to_pylist()
    assert len(scores) == sum(len(o["attributes"]) for o in objects) == metrics["attributes"]
    assert {r["r"] for r in scores} == {0.0} and {r["backend"] for r in scores} == {"rule"}


# ---------------------------------------------------------------------------------- planner


def test_canonical_round_trip_is_exact_on_every_trial(alfred_rows):
    from gala_core.benchmarks.alfred.planner import from_canonical, to_canonical
    from gala_core.data.plans import parse_step

    for r in alfred_rows:
        canonical = to_canonical(list(r["gold_1"]), json.loads(r["meta_json"]))
        assert all(parse_step(s).known for s in canonical), canonical
        assert from_canonical(canonical) == list(r["gold_1"])


def test_planner_inputs_name_every_gold_argument_once_per_type(small):
    from gala_core.benchmarks.alfred.planner import planner_inputs
    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.data.plans import parse_step

    d, picked = small
    objects = read_table(d / "objects.parquet", schema.OBJECTS).to_pylist()
    n_fixtures = 0
    for s in picked:
        objs = [o for o in objects if o["sample_id"] == s["sample_id"]]
        sample, named = planner_inputs(s, objs, "gold_1")
        labels = [o["label"] for o in named]
        assert len(labels) == len(set(labels))  # one mention per type
        mentions = {"_".join(lab.split()) for lab in labels}
        args = {a for step in sample["gold_1"] for a in parse_step(step).args}
        assert args and args <= mentions, args - mentions
        n_fixtures += sum(1 for o in named if o["object_id"] not in {x["object_id"] for x in objs})
    assert n_fixtures > 0  # lamps, stove burners: named although detect gives them no node


def test_verifier_on_the_perceived_scene_runs_gold_plans(small):
    from gala_core.benchmarks.alfred.planner import (
        perceived_exec,
        perceived_meta,
        planner_inputs,
        select_candidate,
    )
    from gala_core.data import schema
    from gala_core.data.io import read_table

    d, picked = small
    objects = read_table(d / "objects.parquet", schema.OBJECTS).to_pylist()
    cfg = alfred_config()
    scores = []
    for s in picked:
        objs = [o for o in objects if o["sample_id"] == s["sample_id"]]
        _, named = planner_inputs(s, objs, "gold_1")
        meta = perceived_meta({"object_ids": [o["object_id"] for o in named]}, objs)
        assert "pddl_params" not in meta and "task_type" not in meta
        scores.append(perceived_exec(meta, list(s["gold_1"]), cfg))
        broken = ["PutObject(apple, fridge)"] + list(s["gold_1"])
        best, cand = select_candidate([(broken, 0.0), (list(s["gold_1"]), -1.0)], meta, cfg)
        assert best == 1 and cand[1] > cand[0]
    assert sum(scores) / len(scores) > 0.95


def test_failure_causes_name_the_wrong_part(alfred_rows):
    from gala_core.benchmarks.alfred.executor import score_sample
    from gala_core.benchmarks.alfred.planner import failure_cause

    r = next(x for x in alfred_rows if json.loads(x["meta_json"])["task_type"]
             == "pick_and_place_simple")
    meta = json.loads(r["meta_json"])
    gold = list(r["gold_1"])
    assert failure_cause(meta, gold, score_sample(r, gold, EXECUTOR)) is None
    no_put = [s for s in gold if not s.startswith("PutObject")]
    assert failure_cause(meta, no_put, score_sample(r, no_put, EXECUTOR)) == \
        "executes; wrong receptacle"
    ghost = gold[:1] + ["PickupObject(nosuchthing)"]
    assert failure_cause(meta, ghost, score_sample(r, ghost, EXECUTOR)) == \
        "step fails: step names an object the scene lacks"


def test_retrieval_query_can_be_the_goal_sentence():
    from gala_core.benchmarks.alfred.planner import goal_sentence
    from gala_core.planning.retrieval import nearest_plans

    class Words:  # bag of words: shared words decide the nearest task
        vocab = ["apple", "fridge", "walk", "left", "mug"]

        def encode(self, texts):
            import numpy as np

            return np.array([[t.lower().count(w) for w in self.vocab] for t in texts], float)

    train = [{"sample_id": "a", "task": "Put an apple in the fridge", "plan": ["A"]},
             {"sample_id": "b", "task": "Put a mug away\nStep 1: walk left walk left walk left",
              "plan": ["B"]}]
    query = [{"sample_id": "q", "task": "Chill an apple\nStep 1: walk left walk left"}]
    assert nearest_plans(train, query, Words(), "plan")[0]["plan"] == ["B"]
    assert nearest_plans(train, query, Words(), "plan", goal_sentence)[0]["plan"] == ["A"]
