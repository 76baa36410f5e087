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
    assert normalise_verb("cut") == ("slice", True)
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



def _hostile_plans() -> dict[str, str]:
    """The hostile plans that measure/bench_hostile_plans.py times, one definition."""
    from gala_core.data.hostile_plans import hostile_plans

    return hostile_plans()


def test_hostile_plans_parse_to_a_bounded_recorded_result():
    """Huge, binary, emoji and unbalanced input: the parse is bounded and records each cut."""
    from gala_core.data.plans import (
        CUT_MARK,
        MAX_PLAN_CHARS,
        MAX_PLAN_STEPS,
        MAX_STEP_CHARS,
        split_steps,
    )

    for name, text in _hostile_plans().items():
        raw = split_steps(text)
        steps = parse_plan(text)
        assert 0 < len(steps) <= MAX_PLAN_STEPS + 2, name
        assert [s.raw for s in steps] == raw, name
        assert all(len(s.raw) <= MAX_STEP_CHARS + 80 for s in steps), name
        assert all(len(a) <= MAX_STEP_CHARS for s in steps for a in s.args), name
        cuts = [s for s in steps if s.raw.startswith(CUT_MARK)]
        assert all(not s.known and s.verb == "" for s in cuts), name
        if len(text) > MAX_PLAN_CHARS:  # every one of these is longer than the plan bound
            assert any("plan characters" in s.raw and f"of {len(text)}>" in s.raw
                       for s in cuts), name
        assert parse_plan(raw) == steps, name  # bounding is idempotent
    lines = parse_plan(_hostile_plans()["ten_thousand_lines"])
    assert [s.verb for s in lines[:MAX_PLAN_STEPS]] == ["grab"] * MAX_PLAN_STEPS
    assert f"steps: kept {MAX_PLAN_STEPS}" in lines[MAX_PLAN_STEPS].raw
    word = parse_plan("a" * 100_000)
    assert word[0].raw.startswith("a" * MAX_STEP_CHARS + " " + CUT_MARK)
    assert f"step characters: kept 500 of {MAX_PLAN_CHARS}>" in word[0].raw


def test_verb_table_holds_train_spellings_only_and_val_is_covered(actplan_root):
    """Every table spelling is written in some train plan; val plans (held out) are covered
    through the generic rules."""
    import re

    from gala_core.benchmarks.actplan1k.dataset import load_instances
    from gala_core.data.plans import _BARE_RE, _CALL_RE

    rows, _ = load_instances(actplan_root, progress=False)
    written: dict[str, set[str]] = {"train": set(), "val": set()}
    plans: dict[str, list] = {"train": [], "val": []}
    for r in rows:
        for col in ("gold_1", "gold_2", "gpt4v_plan", "gemini_plan"):
            if r.get(col):
                plans[r["split"]].append(r[col])
                for step in parse_plan(r[col]):
                    m = _CALL_RE.match(step.raw) or _BARE_RE.match(step.raw)
                    verb = (m.group(1) if m and m.groups() else (m.group(0) if m else ""))
                    written[r["split"]].add(re.sub(r"[\s\-]+", "_", verb.lower()).strip("_"))
    spellings = {s for vs in VERB_TABLE.values() for s in vs}
    assert spellings and spellings <= written["train"], sorted(spellings - written["train"])
    val = verb_coverage(plans["val"])
    assert val["steps"] > 1000 and val["occurrence_share"] >= 0.99, val["unknown"]


def test_unseen_spellings_reach_their_verb_by_the_generic_rules():
    # typos (edit distance), a known prefix, synonyms (MiniLM): none of these is in the table
    for spelling, verb in (("plcae_inside", "place_inside"), ("swtich_off", "switch_off"),
                           ("sweep_to", "sweep"), ("apply_soap", "apply"),
                           ("put_inside", "place_inside"), ("dip_into", "soak")):
        assert spelling not in {s for vs in VERB_TABLE.values() for s in vs}
        assert normalise_verb(spelling) == (verb, True), spelling
    assert normalise_verb("levitate") == ("levitate", False)
    assert normalise_verb("x" * 10_000)[1] is False
