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
              "extra_object_share", "unopened_containers", "text_count_shortfall",
              "ref_count_shortfall"):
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


def test_instances_that_start_in_different_states_are_not_interchangeable():
    # two cookies, one burnt: boxing the burnt one is not what a reference boxing the other did
    objects = {"cookie_1": "cookie", "cookie_2": "cookie", "cup_1": "cup", "cup_2": "cup",
               "box_1": "box"}
    init = {("ontop", "cookie_1", "t"), ("ontop", "cookie_2", "t"), ("burnt", "cookie_2"),
            ("ontop", "cup_1", "t"), ("ontop", "cup_2", "t")}
    cand = delta({("inside", "cookie_2", "box_1"), ("ontop", "cookie_1", "t"),
                  ("inside", "cup_2", "box_1"), ("ontop", "cup_1", "t"),
                  ("burnt", "cookie_2")}, init)
    ref = delta({("inside", "cookie_1", "box_1"), ("ontop", "cookie_2", "t"),
                 ("inside", "cup_1", "box_1"), ("ontop", "cup_2", "t"),
                 ("burnt", "cookie_2")}, init)
    # the cups (alike at the start) still swap; the cookies do not
    assert rename(cand, ref, objects, init) == {"cup_2": "cup_1", "cup_1": "cup_2"}
    # without the start states both swap (the old reading)
    assert rename(cand, ref, objects) == {"cup_2": "cup_1", "cup_1": "cup_2",
                                          "cookie_2": "cookie_1", "cookie_1": "cookie_2"}


def test_a_burnt_instance_moved_does_not_recall_a_reference_that_moved_the_other():
    burnt = parse_problem(TOY.replace("(ontop lamp.n.02_1 table.n.02_1)",
                                      "(ontop lamp.n.02_1 table.n.02_1) (burnt cup.n.01_2)"))
    assert _features(burnt, _move("cup.n.01_2"), [_move("cup.n.01_1")])["ref_state_recall"] == 0.0
    assert _features(burnt, _move("cup.n.01_1"), [_move("cup.n.01_1")])["ref_state_recall"] == 1.0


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


class _TextEmbedder:
    """One orthogonal unit vector per distinct text (LCS counts equal steps only)."""

    def __init__(self):
        self.index: dict[str, int] = {}

    def encode(self, texts):
        import numpy as np

        for t in texts:
            self.index.setdefault(t, len(self.index))
        out = np.zeros((len(texts), 64), dtype=np.float32)
        for row, t in enumerate(texts):
            out[row, self.index[t] % 64] = 1.0
        return out


def _sample():
    # gold style 1 boxes the plate, gold style 2 the second cup, the candidate the first cup:
    # against style 1 alone the candidate's final state shares nothing, against style 2 all
    return {"sample_id": "s1", "split": "train", "scene": "x", "activity": "a",
            "variant": "normal", "bddl_ok": True, "bddl": TOY, "bddl_path": "toy.bddl",
            "problems": [], "task": "Put a cup into the box.",
            "gold_1": _move("plate.n.01_1"), "gold_2": _move("cup.n.01_2"),
            "gpt4v_plan": _move("cup.n.01_1"), "gemini_plan": _move("cup.n.01_1")}


def _eval_cfg():
    from tests.support.conf import evaluate_cfg

    return evaluate_cfg(judge="goal")


def test_both_gold_styles_are_the_references_of_a_labelled_plan():
    from gala_core.evaluation import metrics as ev

    sample = _sample()
    rows, _, _ = ev.evaluate_source([sample], "gpt4v", _eval_cfg(), embedder=_TextEmbedder(),
                                    progress=False)
    both = ev.features_of(rows[0])
    alone = ev.features_of(ev.score_samples([sample], {"s1": sample["gpt4v_plan"]},
                                            {"s1": sample["gold_1"]}, _eval_cfg(),
                                            embedder=_TextEmbedder(), progress=False)[0])
    # the candidate matches only the second style: it gets the credit only with both
    assert alone["ref_state_f1"] == 0.0 and both["ref_state_f1"] == 1.0
    assert alone["extra_placements"] == 1.0 and both["extra_placements"] == 0.0
    assert alone["extra_object_share"] > 0.0 and both["extra_object_share"] == 0.0
    # the features that are not reference-relative still read gold style 1 alone
    assert alone["action_recall"] == both["action_recall"]
    assert alone["lcs"] == both["lcs"]
    # Gemini's plans are scored against style 2 with style 1 beside it: the same best match
    gem, _, _ = ev.evaluate_source([sample], "gemini", _eval_cfg(), embedder=_TextEmbedder(),
                                   progress=False)
    assert ev.features_of(gem[0])["ref_state_f1"] == 1.0


def test_a_candidate_is_never_its_own_reference():
    from gala_core.evaluation import metrics as ev

    sample = _sample()
    assert ev.source_references([sample], "gpt4v") == {"s1": [sample["gold_2"]]}
    assert ev.source_references([sample], "gemini") == {"s1": [sample["gold_1"]]}
    # the cross-style gold pairs, and the negatives made from a gold style, get no other
    # reference: the only other one is the candidate (or its source) itself
    assert ev.source_references([sample], "gold_2_vs_1") == {"s1": []}
    assert ev.source_references([sample], "gold_1_vs_2") == {"s1": []}
    assert ev.other_references([sample], "gold_1", "gold_2") == {"s1": []}
    # a planner's predictions against evaluate.reference get the other style
    assert ev.source_references([sample], "preds.jsonl", "gold_1") == {"s1": [sample["gold_2"]]}
    rows, _, _ = ev.evaluate_source([sample], "gold_2_vs_1", _eval_cfg(),
                                    embedder=_TextEmbedder(), progress=False)
    f = ev.features_of(rows[0])
    # style 2 (the candidate) boxes cup 2; were it its own reference, F1 would be 1
    assert f["ref_state_f1"] == 0.0 and f["extra_placements"] == 1.0
    alone = ev.score_samples([sample], {"s1": sample["gold_2"]}, {"s1": sample["gold_1"]},
                             _eval_cfg(), embedder=_TextEmbedder(), progress=False)[0]
    assert f == ev.features_of(alone)


FRIDGE = """(define (problem fridge) (:domain igibson)
  (:objects apple.n.01_1 apple.n.01_2 - apple.n.01
            electric_refrigerator.n.01_1 - electric_refrigerator.n.01
            table.n.02_1 - table.n.02 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
  (:init (inside apple.n.01_1 electric_refrigerator.n.01_1) (ontop apple.n.01_2 table.n.02_1)
         (onfloor electric_refrigerator.n.01_1 floor.n.01_1)
         (inroom table.n.02_1 kitchen) (inroom floor.n.01_1 kitchen)
         (inroom electric_refrigerator.n.01_1 kitchen) (onfloor agent.n.01_1 floor.n.01_1))
  (:goal (and (ontop apple.n.01_1 table.n.02_1) (inside apple.n.01_2 electric_refrigerator.n.01_1))))"""


def test_a_container_the_reference_opens_and_the_candidate_never_does():
    fridge = parse_problem(FRIDGE)
    take_out = ["walk_to(electric_refrigerator.n.01_1)", "open(electric_refrigerator.n.01_1)",
                "grab(apple.n.01_1)", "close(electric_refrigerator.n.01_1)",
                "walk_to(table.n.02_1)", "place_on_top(table.n.02_1, apple.n.01_1)"]
    no_open = [s for s in take_out if not s.startswith("open(")]

    def unopened(plan, refs):
        return _features(fridge, plan, refs)["unopened_containers"]

    assert unopened(take_out, [take_out]) == 0.0
    # taken out of the fridge (it starts inside) and the fridge closed, never opened
    assert unopened(no_open, [take_out]) == 1.0
    # put into it without opening it
    put_in = ["walk_to(table.n.02_1)", "grab(apple.n.01_2)",
              "walk_to(electric_refrigerator.n.01_1)",
              "place_inside(electric_refrigerator.n.01_1, apple.n.01_2)"]
    assert unopened(put_in, [take_out]) == 1.0
    # no reference opens it: no evidence either way
    assert unopened(no_open, [no_open]) == 0.0
    # a plan that never touches the fridge misses no opening
    assert unopened(["walk_to(table.n.02_1)", "grab(apple.n.01_2)"], [take_out]) == 0.0
