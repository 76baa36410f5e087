"""ALFRED: adapter, scene, executor (each action's preconditions and effects), task-type goals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gala_core.benchmarks.alfred.dataset import is_alfred_root, load_instances
from gala_core.benchmarks.alfred.executor import (
    APPLIANCE,
    ARITY,
    TASK_TYPES,
    AlfredState,
    execute_plan,
    execute_step,
    parse_step,
    score_sample,
)
from gala_core.benchmarks.alfred.scene import object_rows, scene_things
from gala_core.params import benchmark_params, conf_section
from tests.support.conf import alfred_config

EXECUTOR = conf_section("benchmarks.alfred.executor", ["benchmark=[alfred]"])


@pytest.fixture(scope="module")
def alfred_rows(alfred_root):
    rows, _ = load_instances(alfred_root, step_instructions=True, progress=False)
    return rows


@pytest.fixture(scope="module")
def by_type(alfred_rows):
    out: dict[str, list[dict]] = {}
    for r in alfred_rows:
        if r["split"] == "train":
            out.setdefault(json.loads(r["meta_json"])["task_type"], []).append(r)
    return out


def meta(row):
    return json.loads(row["meta_json"])


def first(by_type, task_type, sliced=None, having=()):
    for r in by_type[task_type]:
        m = meta(r)
        if having and not set(having) <= set(AlfredState.initial(m).by_key):
            continue
        if sliced is None or bool(m["pddl_params"]["object_sliced"]) == sliced:
            if execute_plan(m, r["gold_1"], alfred_config()).goal_satisfied:
                return r
    raise AssertionError(f"no passing {task_type} trial")


# ---------------------------------------------------------------------------------- adapter


def test_adapter_counts_splits_and_gold_format(alfred_rows):
    splits = {}
    for r in alfred_rows:
        splits[r["split"]] = splits.get(r["split"], 0) + 1
    assert splits == {"train": 2435, "val": 242}
    assert not [r for r in alfred_rows if r["problems"]]
    r = alfred_rows[0]
    assert r["dataset"] == "alfred" and r["variant"] == "normal" and not r["bddl_ok"]
    assert all(parse_step(s)[2] is None for s in r["gold_1"])
    assert not any(s.startswith("NoOp") for row in alfred_rows for s in row["gold_1"])
    # the goal sentence first, then one line per step instruction
    assert r["task"].splitlines()[1].startswith("Step 1: ")
    # nothing from the gold plan leaks into meta_json
    assert all("planner_action" not in row["meta_json"] and "high_pddl" not in row["meta_json"]
               for row in alfred_rows)


def test_adapter_records_malformed_trial(alfred_root, tmp_path):
    src = next((alfred_root / "json_2.1.0" / "train").glob("*/*/traj_data.json"))
    good = tmp_path / "json_2.1.0" / "train" / src.parent.parent.name / src.parent.name
    good.mkdir(parents=True)
    shutil.copy(src, good / "traj_data.json")
    bad = tmp_path / "json_2.1.0" / "valid_seen" / "task-x-None-None-1" / "trial_0"
    bad.mkdir(parents=True)
    (bad / "traj_data.json").write_text("{not json")
    shutil.copytree(alfred_root / "layouts", tmp_path / "layouts")
    assert is_alfred_root(tmp_path) and not is_alfred_root(alfred_root / "layouts")
    rows, _ = load_instances(tmp_path, progress=False)
    assert len(rows) == 2
    broken = next(r for r in rows if r["split"] == "val")
    assert broken["problems"] and "unreadable" in broken["problems"][0]
    assert score_sample(broken, ["GotoLocation(sofa)"], EXECUTOR)["excluded"]
    assert not next(r for r in rows if r["split"] == "train")["problems"]


# ------------------------------------------------------------------------------------ scene


def test_scene_objects_have_real_positions(alfred_rows):
    r = alfred_rows[0]
    m = meta(r)
    rows = object_rows(r["sample_id"], m)
    pose = m["object_poses"][0]
    match = [o for o in rows if o["category"] == pose["name"].split("_")[0]
             and o["x"] == pose["x"] and o["y"] == pose["z"] and o["z"] == pose["y"]]
    assert match, "object rows carry THOR x, z as x, y and the height as z"
    # height is z: in some trial an upper cabinet hangs over the counter top below it (near in
    # x, y, far apart in z); THOR's y (height) and z (depth) swapped would split nothing
    stacked = 0
    for trial in alfred_rows:
        objs = object_rows(trial["sample_id"], meta(trial))
        cabinets = [o for o in objs if o["category"] == "Cabinet"]
        counters = [o for o in objs if o["category"] == "CounterTop"]
        stacked += any(abs(c["x"] - t["x"]) < 0.6 and abs(c["y"] - t["y"]) < 0.6
                       and c["z"] - t["z"] > 0.5 for c in cabinets for t in counters)
        if stacked >= 5:
            break
    assert stacked >= 5, "no upper cabinet above a counter: is the height in z?"
    receptacles = [o for o in rows if "receptacle" in o["attributes"] and
                   "pickupable" not in o["attributes"]]
    assert receptacles and all(o["object_id"] in m["receptacles"] for o in receptacles)
    assert any("closed" in o["attributes"] for o in rows if "openable" in o["attributes"])


# --------------------------------------------------------------------- actions, one by one


def run(state, step, cfg=None):
    action, args, problem = parse_step(step)
    assert problem is None, problem
    return execute_step(state, action, args, cfg or alfred_config())


def test_pickup_put_one_object_in_hand(by_type):
    r = first(by_type, "pick_and_place_simple", sliced=False)
    m = meta(r)
    target = m["pddl_params"]["object_target"].lower()
    parent = m["pddl_params"]["parent_target"].lower()
    state = AlfredState.initial(m)
    assert not run(state, f"PutObject({target}, {parent})").ok  # holding nothing
    assert run(state, f"GotoLocation({target})").ok
    assert run(state, f"PickupObject({target})").ok and state.holding
    other = next(t.key for t in scene_things(m) if t.kind == "object"
                 and t.key != target)
    res = run(state, f"PickupObject({other})")
    assert not res.ok and "hand full" in res.reason
    assert not run(state, f"PutObject({other}, {parent})").ok  # not what is in hand
    cfg = alfred_config()
    far = next(t.key for t in scene_things(m) if t.kind == "receptacle" and not any(
        state.reachable(i, loc, cfg) for i in state.by_key[t.key] for loc in state.locations()))
    res = run(state, f"PutObject({target}, {far})")
    assert not res.ok and "here" in res.reason  # a receptacle out of reach
    assert run(state, f"GotoLocation({parent})").ok
    assert run(state, f"PutObject({target}, {parent})").ok and state.holding is None
    res = execute_plan(m, r["gold_1"], alfred_config())
    assert res.goal_satisfied and all(res.executable)


def test_open_close_and_closed_receptacles(by_type):
    r = first(by_type, "pick_cool_then_place_in_recep")
    m = meta(r)
    strict = alfred_config(implicit_open=False)
    state = AlfredState.initial(m)
    assert run(state, "GotoLocation(fridge)", strict).ok
    assert not run(state, "CloseObject(fridge)", strict).ok  # already closed
    assert run(state, "OpenObject(fridge)", strict).ok
    assert not run(state, "OpenObject(fridge)", strict).ok  # already open
    assert run(state, "CloseObject(fridge)", strict).ok
    assert not run(state, "OpenObject(countertop)", strict).ok  # not openable
    # ALFWorld semantics: a gold plan that puts into a closed fridge fails without OpenObject
    needs_fridge = [x for x in by_type["pick_and_place_simple"]
                    if meta(x)["pddl_params"]["parent_target"] == "Fridge"
                    and execute_plan(meta(x), x["gold_1"], alfred_config()).goal_satisfied][0]
    assert not all(execute_plan(meta(needs_fridge), needs_fridge["gold_1"], strict).executable)
    assert execute_plan(meta(needs_fridge), needs_fridge["gold_1"], alfred_config()).goal_satisfied


def test_slice_needs_a_knife_and_heat_cool_clean_need_their_appliance(by_type):
    r = first(by_type, "pick_heat_then_place_in_recep", sliced=True,
              having=("fridge", "sinkbasin"))
    m = meta(r)
    target = m["pddl_params"]["object_target"].lower()
    state = AlfredState.initial(m)
    assert run(state, f"GotoLocation({target})").ok
    res = run(state, f"SliceObject({target})")
    assert not res.ok and "knife" in res.reason
    assert run(state, "PickupObject(knife)").ok or run(state, "PickupObject(butterknife)").ok
    assert run(state, f"SliceObject({target})").ok and state.sliced
    assert not run(state, f"HeatObject({target})").ok  # holding the knife
    assert run(state, "GotoLocation(countertop)").ok and run(state, "PutObject("
               f"{state.things[state.holding].key}, countertop)").ok
    assert run(state, f"PickupObject({target})").ok and state.holding in state.sliced
    res = run(state, f"HeatObject({target})")
    assert not res.ok and "microwave" in res.reason
    assert run(state, "GotoLocation(microwave)").ok and run(state, f"HeatObject({target})").ok
    assert state.holding in state.hot
    # the trial was chosen with a fridge and a sink basin in its scene: both checks always run
    assert {"fridge", "sinkbasin"} <= set(state.by_key), sorted(state.by_key)
    assert run(state, "GotoLocation(fridge)").ok and run(state, f"CoolObject({target})").ok
    assert state.holding in state.cool and state.holding not in state.hot
    assert run(state, "GotoLocation(sinkbasin)").ok and run(state, f"CleanObject({target})").ok
    assert state.holding in state.clean


def test_toggle_flips_the_lamp(by_type):
    r = first(by_type, "look_at_obj_in_light")
    m = meta(r)
    lamp = m["pddl_params"]["toggle_target"].lower()
    state = AlfredState.initial(m)
    assert run(state, f"GotoLocation({lamp})").ok
    before = any(state.is_on(i) for i in state.by_key[lamp])
    assert run(state, f"ToggleObject({lamp})").ok
    assert any(state.is_on(i) for i in state.by_key[lamp]) != before
    assert not run(state, "ToggleObject(countertop)").ok or "countertop" not in state.by_key


# ------------------------------------------------------------------------------ goals, plans


@pytest.mark.parametrize("task_type", TASK_TYPES)
def test_each_task_type_goal(by_type, task_type):
    trials = by_type[task_type][:40]
    passed = [execute_plan(meta(r), r["gold_1"], alfred_config()).goal_satisfied for r in trials]
    assert sum(passed) / len(passed) >= 0.9
    assert not execute_plan(meta(trials[0]), [], alfred_config()).goal_satisfied  # nothing done, goal unmet


def test_bad_plans_are_scored_with_a_reason(alfred_rows):
    r = alfred_rows[0]
    cases = {"Teleport(sofa)": "unknown action", "GotoLocation(spaceship)": "unknown location",
             "PickupObject(spaceship)": "unknown object", "PutObject(sofa)": "takes 2",
             "GotoLocation()": "takes 1", "just walk around": "not an action"}
    for step, reason in cases.items():
        out = score_sample(r, [step], EXECUTOR)
        assert out["exec"] == 0.0 and reason in out["first_failure_reason"], (step, out)
    empty = score_sample(r, [], EXECUTOR)
    assert empty["exec"] == 0.0 and empty["corr"] == 0.0
    assert empty["first_failure_reason"] == "empty plan"


def test_gold_without_put_fails_placement_goals(by_type):
    for task_type, trials in by_type.items():
        if task_type == "look_at_obj_in_light":
            continue
        for r in trials[:15]:
            plan = [s for s in r["gold_1"] if not s.startswith("PutObject")]
            assert not execute_plan(meta(r), plan, alfred_config()).goal_satisfied, r["sample_id"]


def test_dropping_one_step_fails_exec_or_goal_mostly(by_type):
    failed = total = 0
    for trials in by_type.values():
        for r in trials[:6]:
            m = meta(r)
            for i in range(len(r["gold_1"])):
                res = execute_plan(m, r["gold_1"][:i] + r["gold_1"][i + 1:], alfred_config())
                total += 1
                failed += (not all(res.executable)) or not res.goal_satisfied
    assert failed / total >= 0.6, failed / total


def test_evaluate_cli_writes_alfred_columns(alfred_root, tmp_path):
    from gala_core.cli import main

    tree = tmp_path / "alfred"
    for src in sorted((alfred_root / "json_2.1.0" / "valid_seen").glob("*/*/traj_data.json"))[:5]:
        dest = tree / "json_2.1.0" / "valid_seen" / src.parent.parent.name / src.parent.name
        dest.mkdir(parents=True)
        shutil.copy(src, dest / "traj_data.json")
    shutil.copytree(alfred_root / "layouts", tree / "layouts")
    out = tmp_path / "out"
    assert main(["evaluate", "--dataset", str(tree), "--plans", "gold", "--out", str(out),
                 "--params", str(tmp_path / "none.yaml")]) == 0
    table = Path(out / "table1.md").read_text()
    assert "| ALFRED Exec | ALFRED LCS | ALFRED Corr |" in table and "ActPlan-1K" not in table
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["all"]["n"] == 5 and metrics["all"]["lcs"] == 1.0


# ------------------------------------------------------------------- parser, tables, cluster

_name = st.from_regex(r"[A-Za-z][A-Za-z ]{0,12}", fullmatch=True)


@given(st.sampled_from(sorted(ARITY)), st.lists(_name, max_size=3))
def test_parse_step_round_trip(action, args):
    action_out, args_out, problem = parse_step(f"{action}({', '.join(args)})")
    assert action_out == action
    assert args_out == [a.lower().replace(" ", "") for a in args if a.strip()]
    ok = len(args_out) == ARITY[action] or (action in APPLIANCE and not args_out)
    assert (problem is None) == ok


@given(st.text(max_size=40))
def test_parse_step_never_raises(text):
    action, args, problem = parse_step(text)
    assert problem is None or isinstance(problem, str)
    assert action is not None or problem is not None


def test_detect_and_cluster_alfred_in_3d(alfred_rows, tmp_path):
    from gala_core.data import schema
    from gala_core.data.io import read_table, write_table
    from gala_core.pipeline.cluster import cluster
    from gala_core.pipeline.detect import detect

    write_table(alfred_rows[:3], tmp_path / "samples.parquet", schema.SAMPLES)
    params = benchmark_params("alfred")  # conf/: scene_graph detection, ALFRED's eps 0.5
    detect(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
           tmp_path / "report.parquet", progress=False)
    objects = read_table(tmp_path / "objects.parquet", schema.OBJECTS).to_pylist()
    assert objects and all(o["z"] is not None for o in objects)
    cluster(params, tmp_path / "objects.parquet", tmp_path / "edges.parquet",
            tmp_path / "inc.parquet", progress=False)
    edges = read_table(tmp_path / "edges.parquet", schema.HYPEREDGES).to_pylist()
    assert edges and all(e["centroid_z"] is not None for e in edges)
    covered = [(e["sample_id"], m) for e in edges for m in e["member_ids"]]
    assert sorted(covered) == sorted((o["sample_id"], o["object_id"]) for o in objects)
