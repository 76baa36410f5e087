"""Symbolic simulator: preconditions, effects, failure reasons, robustness, gold plans."""

from __future__ import annotations

import time

import pytest

from gala_core.data.bddl import parse_problem
from gala_core.data.plans import parse_plan
from gala_core.evaluation.simulator import RULES, exec_score, simulate
from tests.support.conf import sim_config

KITCHEN = """(define (problem k) (:domain igibson)
  (:objects apple.n.01_1 apple.n.01_2 - apple.n.01 cabinet.n.01_1 - cabinet.n.01
            countertop.n.01_1 - countertop.n.01 table.n.02_1 - table.n.02
            stove.n.01_1 - stove.n.01 knife.n.01_1 - knife.n.01 rag.n.01_1 - rag.n.01
            floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
  (:init (ontop apple.n.01_1 countertop.n.01_1) (inside apple.n.01_2 cabinet.n.01_1)
         (ontop knife.n.01_1 countertop.n.01_1) (stained table.n.02_1)
         (ontop rag.n.01_1 table.n.02_1) (not (open cabinet.n.01_1))
         (inroom cabinet.n.01_1 kitchen) (inroom countertop.n.01_1 kitchen)
         (inroom table.n.02_1 kitchen) (inroom stove.n.01_1 kitchen) (inroom floor.n.01_1 kitchen)
         (onfloor agent.n.01_1 floor.n.01_1))
  (:goal (and (forall (?apple.n.01 - apple.n.01) (inside ?apple.n.01 ?cabinet.n.01_1))
              (not (stained ?table.n.02_1)))))"""


@pytest.fixture()
def kitchen():
    return parse_problem(KITCHEN, "kitchen")


def test_correct_plan_reaches_goal(kitchen):
    plan = ("walk_to(countertop) grab(apple) walk_to(cabinet) open(cabinet) "
            "place_inside(cabinet, apple) walk_to(table) wipe(table) close(cabinet)")
    r = simulate(kitchen, plan, config=sim_config())
    assert r.executable == [True] * 7 + [False]  # close: agent is at the table now
    assert "not within reach" in r.first_failure[1] and r.first_failure[0] == 7
    assert r.goal_satisfied and r.unsatisfied == []
    assert exec_score(r) == pytest.approx(7 / 8)


def test_preconditions_and_reasons(kitchen):
    r = simulate(kitchen, "grab(apple)", config=sim_config())
    assert not r.executable[0] and "not within reach" in r.trace[0]["reason"]
    r = simulate(kitchen, "walk_to(cabinet) grab(apple_2)", config=sim_config())
    assert r.executable == [True, False] and "inside closed cabinet" in r.trace[1]["reason"]
    r = simulate(kitchen, "walk_to(countertop) grab(apple_1) walk_to(cabinet) place_inside(cabinet, apple_1)", config=sim_config())
    assert r.executable[-1] is False and "closed" in r.trace[-1]["reason"]
    r = simulate(kitchen, "walk_to(countertop) grab(countertop)", config=sim_config())
    assert "fixture" in r.trace[1]["reason"]
    r = simulate(kitchen, "walk_to(table) place_on_top(table, apple)", config=sim_config())
    assert "not holding" in r.trace[1]["reason"]
    r = simulate(kitchen, "walk_to(table) open(table)", config=sim_config(strict_affordances=True))
    assert "cannot be opened" in r.trace[1]["reason"]
    assert simulate(kitchen, "walk_to(table) open(table)", config=sim_config()).executable == [True, True]


def test_failed_step_records_the_check_that_failed(kitchen):
    plan = ("grab(apple) walk_to(cabinet) grab(apple_2) place_on_top(table, apple) "
            "dance(apple) walk_to(countertop) grab(countertop) grab(apple)")
    r = simulate(kitchen, plan, config=sim_config())
    assert [rec.get("check") for rec in r.trace] == [
        "obj_reachable", None, "obj_not_in_closed", "obj_held", "verb", None, "obj_movable",
        None]
    assert all(("check" in rec) == (not rec["ok"]) for rec in r.trace)
    limited = simulate(kitchen, "walk_to(table) wipe(table)", config=sim_config(max_steps=1))
    assert limited.trace[1]["check"] == "limit"


def test_failed_step_leaves_state_unchanged(kitchen):
    r = simulate(kitchen, "walk_to(cabinet) grab(apple_2)", config=sim_config())
    assert ("inside", "apple.n.01_2", "cabinet.n.01_1") in r.final_state.facts
    assert r.final_state.held == []


def test_hand_capacity_is_a_parameter(kitchen):
    plan = "walk_to(countertop) grab(apple_1) grab(knife) walk_to(table) grab(rag)"
    assert simulate(kitchen, plan, config=sim_config(hand_capacity=2)).executable[-1] is False
    assert simulate(kitchen, plan, config=sim_config(hand_capacity=None)).executable[-1] is True


def test_effects_slice_cook_clean(kitchen):
    r = simulate(kitchen, "walk_to(countertop) slice(apple_1, knife) grab(apple_1) walk_to(stove) "
                          "place_on_top(stove, apple_1) switch_on(stove)", config=sim_config())
    assert all(r.executable)
    f = r.final_state.facts
    assert ("sliced", "apple.n.01_1") in f and ("cooked", "apple.n.01_1") in f
    assert ("toggled_on", "stove.n.01_1") in f
    strict = sim_config(clean_needs_tool=True)
    assert not simulate(kitchen, "walk_to(table) scrub(table)", config=strict).executable[1]
    assert all(simulate(kitchen, "walk_to(table) grab(rag) scrub(table, rag)", config=strict).executable)


def test_bad_input_never_crashes(kitchen):
    for plan in ("", "garbage ))) (( text", "fly(moon)", "grab(unicorn)", "wait", [], ["", "   "]):
        r = simulate(kitchen, plan, config=sim_config())
        assert len(r.executable) == len(r.trace)
        assert all("reason" in t for t, ok in zip(r.trace, r.executable) if not ok)
    r = simulate(kitchen, "fly(moon) grab(unicorn)", config=sim_config())
    assert "unknown verb" in r.trace[0]["reason"] and "unknown object" in r.trace[1]["reason"]
    assert simulate(kitchen, "", config=sim_config()).executable == [] and not simulate(kitchen, "", config=sim_config()).goal_satisfied


def test_ten_thousand_steps_bounded_time(kitchen):
    from gala_core.data.plans import CUT_MARK, MAX_PLAN_STEPS, parse_step

    raw = ["walk_to(countertop)", "grab(apple)", "walk_to(cabinet)", "open(cabinet)",
           "place_inside(cabinet, apple)", "close(cabinet)", "fly(x)", "grab(zz)"] * 1250
    parsed = parse_plan(raw)  # the parser bounds the plan and records the cut
    assert len(parsed) == MAX_PLAN_STEPS + 1 and parsed[-1].raw.startswith(CUT_MARK)
    r = simulate(kitchen, parsed, config=sim_config())
    assert len(r.executable) == MAX_PLAN_STEPS + 1 and not r.executable[-1]
    steps = [parse_step(s, i) for i, s in enumerate(raw)]  # Step lists bypass the parser
    t = time.perf_counter()
    r = simulate(kitchen, steps, config=sim_config(max_steps=20000))
    assert len(r.executable) == 10000
    assert time.perf_counter() - t < 20
    capped = simulate(kitchen, steps[:50], config=sim_config(max_steps=10))
    assert not any(capped.executable[10:]) and "step limit" in capped.trace[10]["reason"]


def test_rule_table_is_documented():
    from pathlib import Path

    from gala_core.evaluation.simulator import rules_markdown

    doc = (Path(__file__).resolve().parents[1] / "docs/simulator.md").read_text()
    assert rules_markdown() in doc, "regenerate the table with simulator.rules_markdown()"
    for verb in RULES:
        assert f"`{verb}`" in doc, verb


def test_every_rule_dispatches_through_the_tables():
    from gala_core.evaluation.simulator import CHECKS, EFFECTS

    kinds = {rule.kind for rule in RULES.values()}
    assert kinds == set(EFFECTS), "a rule kind without an effect, or an effect no rule uses"
    pres = {name for rule in RULES.values() for name in rule.pre}
    assert pres <= set(CHECKS), sorted(pres - set(CHECKS))
    assert len(pres) >= 14


def test_closed_default_explicit_vs_openable():
    text = KITCHEN.replace("(not (open cabinet.n.01_1))", "")
    p = parse_problem(text, "kitchen")
    plan = "walk_to(cabinet) grab(apple_2)"
    # explicit: the BDDL does not say the cabinet is closed, so it is not
    assert simulate(p, plan, config=sim_config(closed_default="explicit")).executable == [
        True, True]
    # openable (the default): an openable thing with no (open x) fact is closed, as BDDL reads it
    r = simulate(p, plan, config=sim_config())
    assert r.executable == [True, False] and "inside closed cabinet" in r.trace[1]["reason"]
    opened = simulate(p, "walk_to(cabinet) open(cabinet) grab(apple_2)", config=sim_config())
    assert opened.executable == [True, True, True]


def test_plural_argument_acts_on_every_instance(kitchen):
    r = simulate(kitchen, "walk_to(countertop) grab(apple_1) walk_to(cabinet) open(cabinet) "
                          "grab(apples) place_inside(cabinet, apples)", config=sim_config())
    assert all(r.executable), r.trace
    assert r.final_state.held == []
    assert r.trace[4]["args"][0]["group"] == ["apple.n.01_1", "apple.n.01_2"]
    assert r.unsatisfied == ["(not (stained table.n.02_1))"]


def test_implicit_grab_and_put_down_by_the_spot(kitchen):
    r = simulate(kitchen, "walk_to(countertop) place_on_top(table, knife)", config=sim_config())
    assert r.executable == [True, False]  # the table is not within reach of the countertop
    r = simulate(kitchen, "walk_to(countertop) place_on_floor(knife)", config=sim_config())
    assert all(r.executable)  # picked up on the way (implicit grab)
    assert ("onfloor", "knife.n.01_1", "floor.n.01_1") in r.final_state.facts
    assert ("nextto", "knife.n.01_1", "countertop.n.01_1") in r.final_state.facts
    strict = sim_config(implicit_grab=False)
    r = simulate(kitchen, "walk_to(countertop) place_on_floor(knife)", config=strict)
    assert "not holding" in r.trace[1]["reason"]


def test_spatial_walk_target_and_undeclared_scene_objects(kitchen):
    r = simulate(kitchen, "walk_to(table) grab(rag) walk_to(under_table) place_on_floor(rag) "
                          "open(door) switch_on(faucet) walk_to(hallway)", config=sim_config())
    assert all(r.executable), r.trace
    assert ("under", "rag.n.01_1", "table.n.02_1") in r.final_state.facts
    assert r.final_state.agent_at == "table.n.02_1"  # an unknown place does not move it
    strict = sim_config(undeclared_scene_objects=False)
    assert simulate(kitchen, "open(door)", config=strict).executable == [False]
    assert simulate(kitchen, "grab(unicorn)", config=sim_config()).executable == [False]


def test_objects_on_one_floor_share_a_spot():
    p = parse_problem("""(define (problem f) (:domain igibson)
      (:objects ball.n.01_1 ball.n.01_2 - ball.n.01 bin.n.01_1 - bin.n.01
                floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
      (:init (onfloor ball.n.01_1 floor.n.01_1) (onfloor ball.n.01_2 floor.n.01_1)
             (onfloor bin.n.01_1 floor.n.01_1) (inroom floor.n.01_1 garage)
             (onfloor agent.n.01_1 floor.n.01_1))
      (:goal (forall (?ball.n.01 - ball.n.01) (inside ?ball.n.01 ?bin.n.01_1))))""", "f")
    r = simulate(p, "walk_to(ball_1) grab(ball_1) grab(ball_2) place_inside(bin, ball_1) "
                    "place_inside(bin, ball_2)", config=sim_config())
    assert all(r.executable) and r.goal_satisfied


def test_spatial_place_targets(kitchen):
    r = simulate(kitchen, "walk_to(table) grab(rag) place_inside(rag, under_table)", config=sim_config())
    assert all(r.executable), r.trace
    assert ("under", "rag.n.01_1", "table.n.02_1") in r.final_state.facts
    assert ("onfloor", "rag.n.01_1", "floor.n.01_1") in r.final_state.facts
    r = simulate(kitchen, "walk_to(table) grab(rag) place_on_top(rag_near_table)", config=sim_config())
    assert all(r.executable) and ("nextto", "rag.n.01_1", "table.n.02_1") in r.final_state.facts
    r = simulate(kitchen, "walk_to(countertop) grab(knife) place_on_top(knife, floor_next_to_stove)", config=sim_config())
    assert r.executable[-1] is False and "not within reach" in r.trace[-1]["reason"]


PAIRS = """(define (problem p) (:domain igibson)
  (:objects bowl.n.01_1 bowl.n.01_2 - bowl.n.01 table.n.02_1 - table.n.02
            countertop.n.01_1 - countertop.n.01 shelf.n.01_1 - shelf.n.01
            chicken.n.01_1 - chicken.n.01 electric_refrigerator.n.01_1 - electric_refrigerator.n.01
            rag.n.01_1 - rag.n.01 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
  (:init (ontop bowl.n.01_1 countertop.n.01_1) (ontop bowl.n.01_2 countertop.n.01_1)
         (ontop chicken.n.01_1 countertop.n.01_1) (ontop rag.n.01_1 countertop.n.01_1)
         (dusty shelf.n.01_1) (open electric_refrigerator.n.01_1)
         (inroom table.n.02_1 kitchen) (inroom countertop.n.01_1 kitchen)
         (inroom shelf.n.01_1 kitchen) (inroom electric_refrigerator.n.01_1 kitchen)
         (inroom floor.n.01_1 kitchen) (onfloor agent.n.01_1 floor.n.01_1))
  (:goal (and (ontop bowl.n.01_2 table.n.02_1) (frozen chicken.n.01_1)
              (not (dusty shelf.n.01_1)))))"""


def test_faithful_reading_rules_and_strict_default():
    """Generic faithful rules: goal tie-break, side by side, cold containers, a rag laid on X."""
    problem = parse_problem(PAIRS, "pairs")
    plan = ("walk_to(countertop) grab(bowl) walk_to(table) place_on_top(table, bowl) "
            "walk_to(countertop) grab(chicken) walk_to(electric_refrigerator) "
            "place_inside(electric_refrigerator, chicken) walk_to(countertop) grab(rag) "
            "walk_to(shelf) place_on_top(shelf, rag)")
    strict = simulate(problem, plan, config=sim_config())
    assert sim_config().reading == "strict" and all(strict.executable)
    assert not strict.goal_satisfied and len(strict.unsatisfied) == 3  # bowl_1, not frozen, dusty
    faithful = simulate(problem, plan, config=sim_config(reading="faithful"))
    assert all(faithful.executable) and faithful.goal_satisfied, faithful.unsatisfied
    grabbed = faithful.trace[1]["args"][0]["instance"]
    assert grabbed == "bowl.n.01_2"  # "bowl" cannot tell them apart: the one the goal needs
    # side by side: one bowl on the table, one on the floor by it, put down from one spot
    side = ("walk_to(countertop) grab(bowl_1) grab(bowl_2) walk_to(table) "
            "place_on_top(table, bowl_1) place_on_floor(bowl_2)")
    two = simulate(problem, side, config=sim_config(reading="faithful"))
    assert all(two.executable) and two.final_state.relation("nextto", "bowl.n.01_1",
                                                            "bowl.n.01_2")
    assert not simulate(problem, side, config=sim_config()).final_state.relation("nextto", "bowl.n.01_1",
                                                            "bowl.n.01_2")
    with pytest.raises(Exception, match="reading"):
        sim_config(reading="lenient")
