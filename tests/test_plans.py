"""Plan parsing: both ActPlan-1K styles, the verb table, bad input, property tests."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from gala_core.data.plans import (
    VERB_TABLE,
    Step,
    format_plan,
    normalise_verb,
    parse_plan,
    parse_step,
    verb_coverage,
)


def test_parse_step_basic_and_spellings():
    s = parse_step("place_inside(basket_1, cookie)", 3)
    assert s == Step(3, "place_inside(basket_1, cookie)", "place_inside", ("basket_1", "cookie"), True)
    for spelling in ("switch-on", "switch_on", "turn_on", "Switch-On", "SWITCH_ON"):
        assert normalise_verb(spelling) == ("switch_on", True)
    for spelling in ("put_on_top", "place_on_top", "place_ontop", "place_op_top"):
        assert normalise_verb(spelling) == ("place_on_top", True)
    assert normalise_verb("put_inside") == ("place_inside", True)
    assert normalise_verb("place_in") == ("place_inside", True)
    assert normalise_verb("chop") == ("slice", True)
    assert normalise_verb("defrost") == ("thaw", True)


def test_unknown_verbs_and_garbage_are_recorded():
    s = parse_step("Levitate(cookie)")
    assert (s.verb, s.known, s.args) == ("levitate", False, ("cookie",))
    g = parse_step("For each apple on the countertop:")
    assert (g.verb, g.known, g.args) == ("", False, ())
    assert parse_step("wait").verb == "wait" and parse_step("wait").args == ()
    assert parse_plan("") == [] and parse_plan([]) == []


def test_both_styles_give_same_steps():
    inline = "walk_to(table_with_cookies) grab(cookie) walk_to(basket_1) place_inside(basket_1, cookie)"
    lines = inline.replace(") ", ")\n")
    a, b = parse_plan(inline), parse_plan(lines)
    assert [(s.verb, s.args) for s in a] == [(s.verb, s.args) for s in b]
    assert [s.index for s in a] == [0, 1, 2, 3]
    assert a[0].args == ("table_with_cookies",)


def test_every_canonical_verb_has_a_simulator_rule():
    from gala_core.evaluation.simulator import RULES

    assert set(VERB_TABLE) == set(RULES)


_ident = st.from_regex(r"[a-z][a-z0-9_]{0,10}", fullmatch=True)
_verb = st.sampled_from(sorted({v for vs in VERB_TABLE.values() for v in vs} | set(VERB_TABLE)))


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_parser_never_crashes(text):
    steps = parse_plan(text)
    assert all(isinstance(s, Step) for s in steps)
    assert [s.index for s in steps] == list(range(len(steps)))
    cov = verb_coverage([text])
    assert cov["steps"] == len(steps) == sum(cov["verbs"].values())
    assert cov["known_steps"] == sum(s.known for s in steps)
    assert 0.0 <= cov["occurrence_share"] <= 1.0 and 0.0 <= cov["distinct_share"] <= 1.0
    assert set(cov["unknown"]) <= set(cov["verbs"])


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(_verb, st.lists(_ident, min_size=0, max_size=3)), min_size=1, max_size=12))
def test_round_trip_both_styles(calls):
    raw = [f"{v}({', '.join(args)})" for v, args in calls]
    for text in ("\n".join(raw), " ".join(raw)):
        steps = parse_plan(text)
        assert [(s.verb, s.args) for s in steps] == [(normalise_verb(v)[0], tuple(a)) for v, a in calls]
        assert all(s.known for s in steps)
    steps = parse_plan(" ".join(raw))
    assert parse_plan(format_plan(steps, "line")) == parse_plan(format_plan(steps, "inline"))


def test_verb_coverage_on_gold_plans(actplan_root):
    rows = [json.loads(line) for line in (actplan_root / "bleu-cls/data/finetuning_data.jsonl").open()]
    plans = [p for r in rows for k in ("gold_gpt", "gold_gemini") for p in r[k]]
    plans += [p.read_text() for p in actplan_root.glob("annotation/**/plan_gold_*.txt")]
    cov = verb_coverage(plans)
    assert cov["steps"] > 10000
    assert cov["occurrence_share"] >= 0.99
    assert cov["distinct_share"] >= 0.85
