"""The defects the train audit of Corr found (issue 30), each on a small constructed problem:
each test fails on the code before its fix."""

from __future__ import annotations

from gala_core.data.bddl import parse_problem
from gala_core.evaluation.grounding import Grounder, name_key
from gala_core.evaluation.simulator import initial_state, simulate
from tests.support.conf import sim_config

INTENDED = sim_config(reading="intended")
FAITHFUL = sim_config(reading="faithful")
STRICT = sim_config(reading="strict")


def problem(objects: str, init: str, goal: str):
    text = (f"(define (problem t) (:domain igibson) (:objects {objects} "
            "floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01) "
            f"(:init {init} (inroom floor.n.01_1 kitchen) (onfloor agent.n.01_1 floor.n.01_1)) "
            f"(:goal (and {goal})))")
    return parse_problem(text, "test")


def instances(result, step):
    return [a["instance"] for a in result.trace[step]["args"]]


def test_a_state_word_keeps_its_own_binding():
    p = problem("shoe.n.01_1 shoe.n.01_2 - shoe.n.01 rag.n.01_1 - rag.n.01",
                "(stained shoe.n.01_1) (dusty shoe.n.01_2) (onfloor shoe.n.01_1 floor.n.01_1) "
                "(onfloor shoe.n.01_2 floor.n.01_1) (onfloor rag.n.01_1 floor.n.01_1)",
                "(not (stained shoe.n.01_1)) (not (dusty shoe.n.01_2))")
    assert name_key("dusty_shoe_1", p) != name_key("stained_shoe_1", p)
    assert name_key("soaked_rag", p) == name_key("rag", p)  # no rag is soaked at :init
    plan = ["walk_to(floor)", "grab(rag)", "clean(dusty_shoe_1, rag)",
            "clean(stained_shoe_1, rag)"]
    r = simulate(p, plan, config=INTENDED)
    # the first dusty shoe is shoe 2, the first stained one shoe 1: two names, two shoes
    assert instances(r, 2)[0] == "shoe.n.01_2"
    assert instances(r, 3)[0] == "shoe.n.01_1" and r.trace[3]["args"][0]["how"] != "bound-name"
    assert r.goal_satisfied, r.unsatisfied


def test_a_room_qualified_name_reads_the_room_before_the_index():
    p = problem("pad.n.01_1 pad.n.01_2 - pad.n.01 table.n.02_1 table.n.02_2 - table.n.02",
                "(ontop pad.n.01_1 table.n.02_1) (ontop pad.n.01_2 table.n.02_2) "
                "(inroom table.n.02_1 kitchen) (inroom table.n.02_2 living_room)",
                "(onfloor pad.n.01_2 floor.n.01_1)")
    g = Grounder(p)
    state = initial_state(p, STRICT)
    # pad 1 is in the kitchen: the living room's first pad is pad 2, under every reading
    assert g.resolve("living_room_pad1", state).instance == "pad.n.01_2"
    assert g.resolve("living_room_pad_1", state).instance == "pad.n.01_2"
    assert g.resolve("kitchen_pad_1", state).instance == "pad.n.01_1"
    assert g.resolve("pad_2", state).instance == "pad.n.01_2"  # no room: the index itself
    plan = ["walk_to(living_room_table)", "grab(living_room_pad1)", "walk_to(floor)",
            "place_on_floor(living_room_pad1)"]
    for cfg in (STRICT, INTENDED):
        r = simulate(p, plan, config=cfg)
        assert instances(r, 1) == ["pad.n.01_2"] and r.goal_satisfied, r.trace


def test_a_cleaning_tool_cleans_what_it_is_laid_on_not_what_it_is_put_next_to():
    p = problem("pan.n.01_1 - pan.n.01 rag.n.01_1 - rag.n.01 stove.n.01_1 - stove.n.01 "
                "countertop.n.01_1 - countertop.n.01 knife.n.01_1 - knife.n.01 "
                "peach.n.03_1 - peach.n.03",
                "(inroom stove.n.01_1 kitchen) (inroom countertop.n.01_1 kitchen) "
                "(stained stove.n.01_1) (stained pan.n.01_1) (ontop pan.n.01_1 stove.n.01_1) "
                "(ontop rag.n.01_1 countertop.n.01_1) (ontop knife.n.01_1 countertop.n.01_1) "
                "(ontop peach.n.03_1 countertop.n.01_1)",
                "(not (stained stove.n.01_1))")
    # the rag put next to the pan rests on the stove the pan stands on: that is no wipe of
    # the stove (nor of the pan)
    beside = ["walk_to(countertop)", "grab(rag)", "walk_to(stove)", "place_next_to(pan, rag)"]
    for cfg in (FAITHFUL, INTENDED):
        r = simulate(p, beside, config=cfg)
        assert all(r.executable), r.first_failure
        assert ("ontop", "rag.n.01_1", "stove.n.01_1") in r.final_state.facts
        assert not r.goal_satisfied
        assert ("stained", "pan.n.01_1") in r.final_state.facts
        on = simulate(p, beside[:3] + ["place_on_top(stove, rag)"], config=cfg)
        assert on.goal_satisfied  # laid on the stove itself: the annotators' wipe
    knife = ["walk_to(countertop)", "grab(knife)", "place_next_to(peach, knife)"]
    r = simulate(p, knife, config=INTENDED)
    assert all(r.executable) and ("sliced", "countertop.n.01_1") not in r.final_state.facts
    assert ("sliced", "peach.n.03_1") not in r.final_state.facts
    r = simulate(p, knife[:2] + ["place_on_top(peach, knife)"], config=INTENDED)
    assert ("sliced", "peach.n.03_1") in r.final_state.facts


def test_a_floor_is_never_the_moved_object():
    p = problem("detergent.n.02_1 - detergent.n.02 shelf.n.01_1 - shelf.n.01",
                "(ontop detergent.n.02_1 shelf.n.01_1) (inroom shelf.n.01_1 kitchen)",
                "(onfloor detergent.n.02_1 floor.n.01_1)")
    # implicit grab: the detergent is not held, so "what is held" cannot pick the object
    plan = ["walk_to(shelf)", "place_on_top(detergent, floor)"]
    for cfg in (STRICT, INTENDED):
        r = simulate(p, plan, config=cfg)
        assert instances(r, 1) == ["detergent.n.02_1", "floor.n.01_1"], r.trace[1]
        assert r.goal_satisfied, r.trace


def test_a_goal_over_an_object_declared_nowhere_else_is_reported_not_scored():
    p = problem("rag.n.01_1 - rag.n.01 sink.n.01_1 - sink.n.01",
                "(onfloor rag.n.01_1 floor.n.01_1) (inroom sink.n.01_1 kitchen) "
                "(onfloor towel.n.01_1 floor.n.01_1)",
                "(nextto rag.n.01_1 sink.n.01_1) (nextto rag.n.01_2 sink.n.01_1) "
                "(onfloor towel.n.01_1 floor.n.01_1)")
    # towel 1 is undeclared but in :init (a scene object); rag 2 is in the goal only
    assert p.goal_only == ["rag.n.01_2"]
    assert "rag.n.01_2" in p.goal_problem and "declared nowhere else" in p.goal_problem
    declared = problem("rag.n.01_1 - rag.n.01", "(onfloor rag.n.01_1 floor.n.01_1)",
                       "(onfloor rag.n.01_1 floor.n.01_1)")
    assert declared.goal_only == [] and declared.goal_problem is None


def test_evaluation_excludes_an_unscorable_goal_with_its_reason():
    from gala_core.evaluation.metrics import score_samples

    text = ("(define (problem t) (:domain igibson) (:objects rag.n.01_1 - rag.n.01 "
            "floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01) (:init "
            "(onfloor rag.n.01_1 floor.n.01_1) (inroom floor.n.01_1 kitchen) "
            "(onfloor agent.n.01_1 floor.n.01_1)) (:goal (and (onfloor rag.n.01_2 "
            "floor.n.01_1))))")
    sample = {"sample_id": "s1", "split": "train", "scene": "x", "activity": "a",
              "variant": "normal", "bddl_ok": True, "bddl": text, "bddl_path": "p.bddl",
              "problems": []}
    rows = score_samples([sample], {"s1": ["walk_to(floor)"]}, {}, _evaluate_cfg(),
                         embedder=_NoEmbedder(), progress=False)
    assert rows[0]["excluded"].startswith("unscorable goal: :goal names rag.n.01_2")
    assert rows[0]["goal"] is None and rows[0]["corr"] is None


class _NoEmbedder:
    def encode(self, texts):
        import numpy as np

        return np.zeros((len(texts), 4), dtype=np.float32)


def _evaluate_cfg():
    from gala_core.params import conf_section

    return {**conf_section("evaluate"), "judge": "goal"}


def test_a_room_qualified_index_counts_the_room_as_it_was_at_the_start():
    p = problem("pad.n.01_1 pad.n.01_2 pad.n.01_3 - pad.n.01 table.n.02_1 table.n.02_2 - "
                "table.n.02 sink.n.01_1 - sink.n.01",
                "(ontop pad.n.01_1 table.n.02_1) (ontop pad.n.01_2 table.n.02_1) "
                "(ontop pad.n.01_3 table.n.02_2) (inroom table.n.02_1 living_room) "
                "(inroom table.n.02_2 kitchen) (inroom sink.n.01_1 kitchen)",
                "(soaked pad.n.01_1) (soaked pad.n.01_2) (not (soaked pad.n.01_3))")
    # once both living-room pads are in the kitchen, "living_room_pad2" still names pad 2
    plan = ["walk_to(living_room_table)", "grab(living_room_pad1)", "grab(living_room_pad2)",
            "walk_to(sink)", "place_inside(sink, living_room_pad1)", "soak(living_room_pad1)",
            "soak(living_room_pad2)"]
    for cfg in (STRICT, INTENDED):
        r = simulate(p, plan, config=cfg)
        assert [instances(r, i)[0] for i in (1, 2, 4, 5, 6)] == [
            "pad.n.01_1", "pad.n.01_2", "pad.n.01_1", "pad.n.01_1", "pad.n.01_2"], r.trace
        assert r.goal_satisfied, r.unsatisfied


def test_the_tool_of_a_tool_verb_is_the_cleaning_tool_whichever_is_in_hand():
    p = problem("shoe.n.01_1 - shoe.n.01 rag.n.01_1 - rag.n.01 sink.n.01_1 - sink.n.01",
                "(stained shoe.n.01_1) (onfloor shoe.n.01_1 floor.n.01_1) "
                "(inside rag.n.01_1 sink.n.01_1) (inroom sink.n.01_1 kitchen)",
                "(not (stained shoe.n.01_1))")
    # the shoe is in hand, the rag in the sink at hand: the rag (a cleaning tool in the
    # taxonomy) cleans the shoe, not the shoe the rag
    plan = ["walk_to(shoe)", "grab(shoe)", "walk_to(sink)", "clean(shoe, rag)"]
    for cfg in (STRICT, FAITHFUL, INTENDED):
        r = simulate(p, plan, config=cfg)
        assert instances(r, 3) == ["shoe.n.01_1", "rag.n.01_1"], r.trace[3]
        assert r.goal_satisfied, r.unsatisfied
    # neither argument a tool: the rule keeps what is held as the tool (here nothing moves)
    r = simulate(p, ["walk_to(sink)", "clean(sink, shoe)"], config=STRICT)
    assert instances(r, 1)[0] == "sink.n.01_1" and not r.goal_satisfied


def test_a_relational_name_counts_the_related_ones_when_the_plan_numbers_them_so():
    p = problem("plate.n.04_1 plate.n.04_2 plate.n.04_3 - plate.n.04 table.n.02_1 - table.n.02 "
                "carton.n.02_1 - carton.n.02",
                "(ontop plate.n.04_1 table.n.02_1) (onfloor plate.n.04_2 floor.n.01_1) "
                "(onfloor plate.n.04_3 floor.n.01_1) (onfloor carton.n.02_1 floor.n.01_1) "
                "(open carton.n.02_1) (inroom table.n.02_1 kitchen)",
                "(inside plate.n.04_2 carton.n.02_1) (inside plate.n.04_3 carton.n.02_1) "
                "(ontop plate.n.04_1 table.n.02_1)")
    # plate 1 is on the table: "plate_on_floor_1" / "_2" number the two plates on the floor
    plan = ["walk_to(floor)", "grab(plate_on_floor_1)", "grab(plate_on_floor_2)",
            "walk_to(carton)", "place_inside(carton, plate_on_floor_1)",
            "place_inside(carton, plate_on_floor_2)"]
    for cfg in (STRICT, INTENDED):
        r = simulate(p, plan, config=cfg)
        assert [instances(r, i)[0] for i in (1, 2, 4, 5)] == [
            "plate.n.04_2", "plate.n.04_3", "plate.n.04_2",
            "plate.n.04_3"], r.trace
        assert r.goal_satisfied, r.unsatisfied
    # names that agree with the plates' own numbers keep them
    agree = [s.replace("floor_1", "floor_3") for s in plan]
    r = simulate(p, agree, config=STRICT)
    assert [instances(r, i)[0] for i in (1, 2)] == ["plate.n.04_3", "plate.n.04_2"]
    assert r.goal_satisfied
    # a plan that names more plates on the floor than lie there: the index is the plate's own
    more = plan + ["grab(plate_on_floor_3)"]
    r = simulate(p, more, config=STRICT)
    assert instances(r, 1)[0] == "plate.n.04_1" and not r.goal_satisfied
    # outside a plan (no plan texts) the index is the plate's own
    assert Grounder(p).resolve("plate_on_floor_1", initial_state(p, STRICT)).instance == \
        "plate.n.04_1"


def test_a_room_named_before_a_trailing_index_is_read_first():
    p = problem("floor.n.01_2 - floor.n.01 trap.n.01_1 trap.n.01_2 - trap.n.01",
                "(inroom floor.n.01_2 corridor) (onfloor trap.n.01_1 floor.n.01_1) "
                "(onfloor trap.n.01_2 floor.n.01_1)",
                "(onfloor trap.n.01_2 floor.n.01_2)")
    g = Grounder(p)
    state = initial_state(p, STRICT)
    # the corridor has one floor (floor 2): its "2nd" floor is no floor 2 of the house, the
    # index numbers the plan's traps; the room decides
    for text in ("floor_corridor2", "floor_corridor_2", "corridor_floor2"):
        assert g.resolve(text, state).instance == "floor.n.01_2", text
    assert g.resolve("floor_corridor1", state).instance == "floor.n.01_2"
    assert g.resolve("floor_2", state).instance == "floor.n.01_2"
    assert g.resolve("floor_1", state).instance == "floor.n.01_1"  # no room: the index
    plan = ["grab(trap_2)", "walk_to(corridor)", "place_on_top(floor_corridor1, trap_2)"]
    r = simulate(p, plan, config=STRICT)
    assert r.goal_satisfied, r.trace


def test_a_held_thing_named_by_where_it_was_is_the_one_in_hand():
    p = problem("oatmeal.n.01_1 oatmeal.n.01_2 - oatmeal.n.01 countertop.n.01_1 - countertop.n.01 "
                "cabinet.n.01_1 - cabinet.n.01",
                "(inroom countertop.n.01_1 kitchen) (inroom cabinet.n.01_1 kitchen) (open cabinet.n.01_1) "
                "(ontop oatmeal.n.01_1 countertop.n.01_1) (ontop oatmeal.n.01_2 countertop.n.01_1)",
                "(inside oatmeal.n.01_1 cabinet.n.01_1)")
    plan = ["walk_to(countertop)", "grab(oatmeal_on_countertop)", "walk_to(cabinet)",
            "place_inside(cabinet, oatmeal_on_countertop)"]
    r = simulate(p, plan, config=STRICT)
    # the held oatmeal left the countertop; the name still means it, not the one still there
    assert instances(r, 1) == ["oatmeal.n.01_1"] and instances(r, 3)[0] == "oatmeal.n.01_1"
    assert "+rel-held" in r.trace[3]["args"][0]["how"]
    assert all(r.executable) and r.goal_satisfied, r.trace
