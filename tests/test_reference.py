"""Reference-relative judge features (gala_core/evaluation/reference.py), on constructed
problems: final states with interchangeable instances renamed, what a candidate adds, counts."""

from __future__ import annotations

import pytest

from gala_core.data.bddl import parse_problem
from gala_core.evaluation.goals import goal_literals
from gala_core.evaluation.reference import (
    REFERENCE_FEATURES,
    delta,
    reference_features,
    rename,
    text_counts,
)
from gala_core.evaluation.simulator import simulate
from tests.support.conf import sim_config

TOY = """(define (problem toy) (:domain igibson)
  (:objects cup.n.01_1 cup.n.01_2 - cup.n.01 box.n.01_1 - box.n.01 plate.n.01_1 - plate.n.01
            rag.n.01_1 - rag.n.01 bin.n.01_1 - bin.n.01 lamp.n.02_1 - lamp.n.02
            table.n.02_1 - table.n.02 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
  (:init (ontop cup.n.01_1 table.n.02_1) (ontop cup.n.01_2 table.n.02_1)
         (onfloor box.n.01_1 floor.n.01_1) (ontop plate.n.01_1 table.n.02_1)
         (ontop rag.n.01_1 table.n.02_1) (onfloor bin.n.01_1 floor.n.01_1)
         (ontop lamp.n.02_1 table.n.02_1)
         (inroom table.n.02_1 kitchen) (inroom floor.n.01_1 kitchen)
         (onfloor agent.n.01_1 floor.n.01_1))
  (:goal (and (inside cup.n.01_1 box.n.01_1))))"""


def _move(obj: str, target: str = "box.n.01_1", where: str = "table.n.02_1") -> list[str]:
    return [f"walk_to({where})", f"grab({obj})", f"walk_to({target})",
            f"place_inside({target}, {obj})"]


@pytest.fixture(scope="module")
def problem():
    return parse_problem(TOY)


def _features(problem, plan, refs, task=None):
    lits = goal_literals(problem.goal, problem.objects)
    cfg = sim_config()
    ref_results = [simulate(problem, r, config=cfg) for r in refs]
    return reference_features(problem, lits, simulate(problem, plan, config=cfg), ref_results,
                              task)


def test_the_same_plan_matches_its_reference_and_adds_nothing(problem):
    f = _features(problem, _move("cup.n.01_1"), [_move("cup.n.01_1")])
    assert set(f) == set(REFERENCE_FEATURES)
    assert f["ref_state_recall"] == f["ref_state_precision"] == f["ref_state_f1"] == 1.0
    for k in ("extra_switch_on", "format_steps", "extra_verb_share", "extra_placements",
              "extra_object_share", "text_count_shortfall", "ref_count_shortfall"):
        assert f[k] == 0.0, k


def test_interchangeable_instances_are_renamed_one_to_one(problem):
    # the reference boxes cup 1, the candidate cup 2: the same thing done to one set's cup
    f = _features(problem, _move("cup.n.01_2"), [_move("cup.n.01_1")])
    assert f["ref_state_recall"] == 1.0 and f["ref_state_f1"] == 1.0
    # a plate is not a cup: no renaming across categories
    g = _features(problem, _move("plate.n.01_1"), [_move("cup.n.01_1")])
    assert g["ref_state_recall"] == 0.0 and g["ref_state_f1"] == 0.0
    # one to one: the second cup boxed is a change the reference did not make (it names the
    # goal's box), not "the one cup boxed twice"
    h = _features(problem, _move("cup.n.01_1") + _move("cup.n.01_2"), [_move("cup.n.01_1")])
    assert h["ref_state_recall"] == 1.0 and h["ref_state_precision"] == pytest.approx(2 / 3)


def test_rename_maps_by_what_each_instance_went_through():
    objects = {"cup_1": "cup", "cup_2": "cup", "box_1": "box"}
    init = {("ontop", "cup_1", "t"), ("ontop", "cup_2", "t")}
    cand = delta({("inside", "cup_2", "box_1"), ("ontop", "cup_1", "t")}, init)
    ref = delta({("inside", "cup_1", "box_1"), ("ontop", "cup_2", "t")}, init)
    assert rename(cand, ref, objects) == {"cup_2": "cup_1", "cup_1": "cup_2"}
    # identity wins a tie
    assert rename(ref, ref, objects) == {}


def test_a_half_done_plan_recalls_half_of_the_reference_state(problem):
    ref = _move("cup.n.01_1") + _move("cup.n.01_2")
    f = _features(problem, _move("cup.n.01_1"), [ref])
    # over the task's objects (the goal's cup and box): cup 1 in and off the table, cup 2 in
    # the box; cup 2 off the table counts only in the recall over everything
    assert f["ref_state_recall"] == pytest.approx(2 / 3) and f["ref_state_precision"] == 1.0
    assert f["ref_state_all_recall"] == pytest.approx(0.5)
    assert f["ref_count_shortfall"] == pytest.approx(0.5)


def test_what_the_candidate_adds_is_counted_against_every_reference(problem):
    base = _move("cup.n.01_1")
    switch = ["walk_to(lamp.n.02_1)", "switch_on(lamp.n.02_1)"]
    f = _features(problem, base + switch, [base])
    assert f["extra_switch_on"] == 1.0 and f["extra_verb_share"] == pytest.approx(1 / 6)
    # a reference that switches the lamp on too: not an extra
    assert _features(problem, base + switch, [base, base + switch])["extra_switch_on"] == 0.0
    # a loop written as a step, however it is split into lines; a comment
    g = _features(problem, base + ["repeat(grab(cup.n.01_1))"], [base])
    assert g["format_steps"] == 1.0
    split = ["repeat(", "grab(cup.n.01_1)", ")", "// then put it away"]
    assert _features(problem, base + split, [base])["format_steps"] == 3.0
    # the cloth thrown into the bin, which no reference does
    throw = _move("rag.n.01_1", target="bin.n.01_1")
    h = _features(problem, base + throw, [base])
    assert h["extra_placements"] == 1.0 and h["extra_object_share"] > 0.0
    assert _features(problem, base + throw, [base + throw])["extra_placements"] == 0.0


def test_text_counts_read_number_words_and_the_category_names():
    cats = ["cup.n.01", "plate.n.01", "box.n.01"]
    assert text_counts("Put two cups and 3 clean plates into the box.", cats) == {
        "cup.n.01": 2, "plate.n.01": 3}
    assert text_counts("Put the cup into one box.", cats) == {}


def test_text_count_shortfall(problem):
    task = "Put both cups into the box."
    one = _features(problem, _move("cup.n.01_1"), [_move("cup.n.01_1")], task)
    both = _features(problem, _move("cup.n.01_1") + _move("cup.n.01_2"),
                     [_move("cup.n.01_1")], task)
    assert one["text_count_shortfall"] == pytest.approx(0.5)
    assert both["text_count_shortfall"] == 0.0


def test_no_reference_gives_neutral_values(problem):
    f = _features(problem, _move("cup.n.01_1"), [])
    assert f["ref_state_recall"] == f["ref_state_f1"] == 0.0
    assert f["extra_placements"] == f["extra_verb_share"] == f["ref_count_shortfall"] == 0.0


def test_judge_features_take_the_best_of_several_references(problem):
    from gala_core.evaluation.judge import ALL_FEATURES, judge_features

    cfg = sim_config()
    plan = simulate(problem, _move("cup.n.01_1"), config=cfg)
    wrong = simulate(problem, _move("plate.n.01_1"), config=cfg)
    right = simulate(problem, _move("cup.n.01_2"), config=cfg)
    kw = {"lcs": 1.0, "n_plan": 4, "n_ref": 4, "variant": "normal"}
    alone = judge_features(problem, plan, wrong, **kw)
    both = judge_features(problem, plan, wrong, more_refs=[right], **kw)
    assert set(alone) == set(ALL_FEATURES)
    assert alone["ref_state_f1"] == 0.0 and both["ref_state_f1"] == 1.0
    # the other features still read the first reference alone
    assert alone["action_recall"] == both["action_recall"]
