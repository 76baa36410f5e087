"""Synthetic negatives (gala_core/evaluation/negatives.py) and the judge's unfinished-plan
features (gala_core/evaluation/judge.py: UNFINISHED_FEATURES)."""

from __future__ import annotations

import numpy as np
import pytest

from gala_core.data.bddl import parse_problem
from gala_core.data.plans import parse_step
from gala_core.evaluation.goals import goal_literals
from gala_core.evaluation.judge import ALL_FEATURES, UNFINISHED_FEATURES, unfinished_features
from gala_core.evaluation.judge_fit import unfinished_rejection
from gala_core.evaluation.negatives import (
    KINDS,
    PLACING_VERBS,
    broken_order,
    cut_short,
    drop_last_third,
    make_negatives,
    no_opening,
    no_placing,
    repeat_first_half,
)
from gala_core.evaluation.simulator import simulate
from tests.support.conf import sim_config

TOY = """(define (problem toy) (:domain igibson)
  (:objects cup.n.01_1 cup.n.01_2 - cup.n.01 box.n.01_1 - box.n.01 plate.n.01_1 - plate.n.01
            table.n.02_1 - table.n.02 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
  (:init (ontop cup.n.01_1 table.n.02_1) (ontop cup.n.01_2 table.n.02_1)
         (onfloor box.n.01_1 floor.n.01_1) (ontop plate.n.01_1 table.n.02_1)
         (inroom table.n.02_1 kitchen) (inroom floor.n.01_1 kitchen)
         (onfloor agent.n.01_1 floor.n.01_1))
  (:goal (and (inside cup.n.01_1 box.n.01_1) (inside cup.n.01_2 box.n.01_1))))"""

GOLD = ["walk_to(table.n.02_1)", "grab(cup.n.01_1)", "walk_to(box.n.01_1)",
        "place_inside(box.n.01_1, cup.n.01_1)", "walk_to(table.n.02_1)",
        "grab(cup.n.01_2)", "walk_to(box.n.01_1)", "place_inside(box.n.01_1, cup.n.01_2)"]


def _sample(sid: str, activity: str, plan: list[str]) -> dict:
    return {"sample_id": sid, "activity": activity, "bddl": TOY, "bddl_ok": True,
            "bddl_path": None, "gold_2": plan}


def test_each_kind_breaks_the_plan_the_way_it_says():
    assert cut_short(GOLD) == GOLD[:4]
    assert repeat_first_half(GOLD) == GOLD[:4] + GOLD[:4]
    assert drop_last_third(GOLD) == GOLD[:6] and drop_last_third(GOLD[:7]) == GOLD[:5]
    # every spelling of the canonical open goes (cut_open too), closing stays
    assert no_opening(["open(box.n.01_1)", *GOLD, "cut_open(box.n.01_1)",
                       "close(box.n.01_1)"]) == [*GOLD, "close(box.n.01_1)"]
    assert no_placing(GOLD) and all(parse_step(s).verb not in PLACING_VERBS
                                    for s in no_placing(GOLD))
    assert len(no_placing(GOLD)) == len(GOLD) - 2
    broken = broken_order(GOLD)
    assert sorted(broken) == sorted(GOLD) and broken != GOLD
    # each cup is now placed before it is grasped
    for cup in ("cup.n.01_1", "cup.n.01_2"):
        assert broken.index(f"place_inside(box.n.01_1, {cup})") < broken.index(f"grab({cup})")
    # no pair to swap: the plan comes back reversed
    assert broken_order(["open(box.n.01_1)", "close(box.n.01_1)"]) == [
        "close(box.n.01_1)", "open(box.n.01_1)"]


def test_make_negatives_is_deterministic_and_generic():
    samples = [_sample("b", "act_b", GOLD[::-1][:5] + GOLD[:2]), _sample("a", "act_a", GOLD)]
    negs = make_negatives(samples, seed=3)
    assert negs == make_negatives(list(reversed(samples)), seed=3)
    got = {(n["sample_id"], n["kind"]): n["plan"] for n in negs}
    # GOLD opens nothing: removing its opening steps changes nothing and is left out
    assert {k for s, k in got if s == "a"} == set(KINDS) - {"no_opening"}
    opened = make_negatives([_sample("a", "act_a", ["open(box.n.01_1)", *GOLD])], seed=3)
    assert [n["plan"] for n in opened if n["kind"] == "no_opening"] == [GOLD]
    # the moved cups became the one scene object the goal does not name
    swapped = got[("a", "swapped_objects")]
    assert "place_inside(box.n.01_1, plate.n.01_1)" in swapped
    assert not any("cup.n.01" in s for s in swapped)
    # another activity's gold plan, never the sample's own
    assert got[("a", "other_activity")] == samples[0]["gold_2"]
    assert all(n["plan"] != s["gold_2"] for n in negs for s in samples
               if s["sample_id"] == n["sample_id"])
    with pytest.raises(ValueError, match="unknown negative kinds"):
        make_negatives(samples, kinds=["shuffled"])


def test_unfinished_features_fall_when_the_plan_stops_early():
    problem = parse_problem(TOY)
    lits = goal_literals(problem.goal, problem.objects)
    ref = simulate(problem, GOLD, config=sim_config())
    whole = unfinished_features(problem, lits, simulate(problem, GOLD, config=sim_config()), ref)
    assert set(whole) == set(UNFINISHED_FEATURES) and set(UNFINISHED_FEATURES) < set(ALL_FEATURES)
    assert all(v == pytest.approx(1.0) for v in whole.values()), whole
    half = unfinished_features(problem, lits, simulate(problem, cut_short(GOLD), config=sim_config()), ref)
    assert half["ref_place_recall"] == pytest.approx(0.5)
    assert half["ref_step_recall"] == pytest.approx(0.5)
    assert half["ref_last_place_recall"] == pytest.approx(0.5)
    one = unfinished_features(problem, lits, simulate(problem, GOLD[:2], config=sim_config()), ref)
    assert one["goal_object_recall"] == pytest.approx(0.5)  # the box is never touched
    unplaced = unfinished_features(problem, lits, simulate(problem, no_placing(GOLD), config=sim_config()), ref)
    assert unplaced["ref_place_recall"] == 0.0 and unplaced["ref_last_place_recall"] == 0.0
    no_ref = unfinished_features(problem, lits, simulate(problem, GOLD, config=sim_config()), None)
    assert no_ref["ref_place_recall"] == 0.0 and no_ref["goal_object_recall"] == 1.0


def test_unfinished_rejection_counts_only_where_the_whole_gold_is_accepted():
    rows = [{"kind": "cut_short", "source": "g", "sample_id": "a"},
            {"kind": "cut_short", "source": "g", "sample_id": "b"},
            {"kind": "no_placing", "source": "g", "sample_id": "a"}]
    pred = np.array([False, True, True])
    out = unfinished_rejection(pred, rows, {("g", "a")})
    assert out == {"cut_short": 1.0, "no_placing": 0.0}
    assert unfinished_rejection(pred, rows, set()) == {"cut_short": None, "no_placing": None}


def test_faithful_features_read_the_second_pass():
    from gala_core.evaluation.judge import judge_features

    problem = parse_problem(TOY)
    strict, ref = simulate(problem, GOLD, config=sim_config()), simulate(problem, GOLD, config=sim_config())
    kwargs = dict(lcs=1.0, n_plan=len(GOLD), n_ref=len(GOLD), variant="normal")
    same = judge_features(problem, strict, ref, **kwargs)
    assert set(same) == set(ALL_FEATURES)
    assert same["faithful_goal"] == same["goal"] == 1.0
    assert same["faithful_achieved_recall"] == same["achieved_recall"] == 1.0
    # a faithful pass of a plan that stops early is what the faithful features read
    half = simulate(problem, cut_short(GOLD), config=sim_config(reading="faithful"))
    f = judge_features(problem, strict, ref, faithful=(half, ref), **kwargs)
    assert f["goal"] == 1.0 and f["faithful_goal"] == 0.0
    assert f["faithful_achieved_recall"] == pytest.approx(0.5)


def test_the_threshold_sweeps_rejection_index_agrees_with_the_plain_count():
    """fit_judge's precomputed rejection (judge_fit._UnfinishedIndex) gives unfinished_rejection's
    figures at every prediction, gold keys shared by two gold pairs and negatives of no gold
    pair included."""
    from gala_core.evaluation.judge_fit import _UnfinishedIndex

    rng = np.random.default_rng(0)
    gold_keys = [("g", f"s{k % 7}") for k in range(9)]  # s0 and s1 twice
    rows = [{"kind": kind, "source": "g", "sample_id": f"s{rng.integers(0, 9)}"}
            for kind in ("cut_short", "no_placing", "swapped_objects") for _ in range(30)]
    index = _UnfinishedIndex(rows, gold_keys)
    checked = 0
    for _ in range(50):
        pred_neg, pred_gold = rng.random(len(rows)) < 0.5, rng.random(len(gold_keys)) < 0.6
        accepted = {k for k, ok in zip(gold_keys, pred_gold) if ok}
        expected = unfinished_rejection(pred_neg, rows, accepted)
        assert index(pred_neg, pred_gold) == expected
        checked += sum(v is not None for v in expected.values())
    assert checked > 50
    assert index(np.zeros(len(rows), bool), np.zeros(len(gold_keys), bool)) == {
        "cut_short": None, "no_placing": None}


def test_oof_verdicts_give_the_fits_own_out_of_fold_mcc():
    """judge_fit.oof_verdicts (what judge_select / judge_failures read) recomputes the grid
    point fit_judge chose: its labelled verdicts score the MCC fit_judge reported."""
    from sklearn.metrics import matthews_corrcoef

    from gala_core.evaluation.judge_fit import FEATURE_SETS, fit_judge, oof_verdicts

    rng = np.random.default_rng(3)
    names = set(FEATURE_SETS["all"]) | {"exec", "ref_achieved_none", "achieved_recall",
                                        "rel_progress", "ref_places", "placement_recall"}

    def row(k, label):
        feats = {f: float(rng.random()) for f in names}
        feats["goal"] = float(label) if rng.random() < 0.8 else float(not label)
        return {**feats, "label": bool(label), "activity": f"act{k % 8}",
                "source": "gpt4v" if k % 2 else "gemini", "exec": 1.0}

    labelled = [row(k, rng.random() < 0.4) for k in range(160)]
    gold = [{**row(k, True), "sample_id": f"s{k}"} for k in range(40)]
    _, cv = fit_judge(labelled, gold, C_grid=(0.3,), gold_weights=(0.0,),
                      feature_sets=("all",), n_folds=4, min_gold_acceptance=0.0,
                      max_rate_gap=1.0)
    v = oof_verdicts({"labelled": labelled, "gold": gold, "negatives": []}, cv, [], 4)
    y = np.array([r["label"] for r in labelled])
    assert round(float(matthews_corrcoef(y, v["lab"])), 6) == cv["oof_mcc"]
    assert cv["oof_mcc"] > 0.2  # the goal feature carries the label: a real fit, not chance


def test_fit_judge_searches_column_sets_a_caller_passes_without_changing_its_own():
    """``columns``: a measurement script's own feature sets (an extra column) reach the fit and
    oof_verdicts, while judge_fit.FEATURE_SETS (the committed judge's) stays as it was."""
    from sklearn.metrics import matthews_corrcoef

    from gala_core.evaluation import judge_fit
    from gala_core.evaluation.judge_fit import FEATURE_SETS, fit_judge, oof_verdicts

    before = {k: tuple(v) for k, v in FEATURE_SETS.items()}
    rng = np.random.default_rng(5)
    names = set(FEATURE_SETS["all"]) | {"exec", "ref_achieved_none", "achieved_recall",
                                        "rel_progress", "ref_places", "placement_recall"}

    def row(k, label):
        feats = {f: float(rng.random()) for f in names}
        feats["extra"] = float(label)  # only the extra column carries the label
        return {**feats, "label": bool(label), "activity": f"act{k % 8}",
                "source": "gpt4v" if k % 2 else "gemini", "exec": 1.0}

    labelled = [row(k, rng.random() < 0.4) for k in range(160)]
    gold = [{**row(k, True), "sample_id": f"s{k}"} for k in range(40)]
    columns = {"all+extra": (*FEATURE_SETS["all"], "extra")}
    judge, cv = fit_judge(labelled, gold, C_grid=(0.3,), gold_weights=(0.0,),
                          feature_sets=("all+extra",), n_folds=4, min_gold_acceptance=0.0,
                          max_rate_gap=1.0, columns=columns)
    assert cv["feature_set"] == "all+extra" and judge.features[-1] == "extra"
    assert cv["oof_mcc"] > 0.9
    v = oof_verdicts({"labelled": labelled, "gold": gold, "negatives": []}, cv, [], 4,
                     columns=columns)
    y = np.array([r["label"] for r in labelled])
    assert round(float(matthews_corrcoef(y, v["lab"])), 6) == cv["oof_mcc"]
    assert {k: tuple(v) for k, v in judge_fit.FEATURE_SETS.items()} == before
    with pytest.raises(KeyError):
        fit_judge(labelled, gold, C_grid=(0.3,), gold_weights=(0.0,), feature_sets=("all+extra",),
                  n_folds=4, min_gold_acceptance=0.0, max_rate_gap=1.0)
