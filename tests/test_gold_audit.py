"""The gold audit's classes (measure/gold_audit.py), on constructed EVAL rows."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

_SPEC = importlib.util.spec_from_file_location(
    "gold_audit", Path(__file__).resolve().parents[1] / "measure" / "gold_audit.py")
audit = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(audit)

OBJECTS = {"chip.n.04_1": "chip.n.04", "chip.n.04_2": "chip.n.04",
           "carton.n.02_1": "carton.n.02", "carton.n.02_2": "carton.n.02",
           "rag.n.01_1": "rag.n.01", "sink.n.01_1": "sink.n.01", "floor.n.01_1": "floor.n.01"}


def row(steps, unsatisfied):
    return {"trace": json.dumps(steps), "unsatisfied": unsatisfied}


def step(verb, *args, known=True):
    return {"verb": verb, "known": known,
            "args": [{"arg": a, "instance": i, "how": "lemma" if i else "no-match"}
                     for a, i in args]}


def test_literal_objects_names_and_quantified_categories():
    assert audit.literal_objects("(inside chip.n.04_2 carton.n.02_2)", OBJECTS) == {
        "chip.n.04_2", "carton.n.02_2"}
    assert audit.literal_objects(
        "(forall (?chip.n.04 - chip.n.04) (onfloor ?chip.n.04 floor.n.01_1))", OBJECTS) == {
        "chip.n.04_1", "chip.n.04_2"}


def test_each_class_by_its_rule():
    lit = "(nextto rag.n.01_1 sink.n.01_1)"
    # never touched nor named: the plan misses the goal as written
    r = row([step("grab", ("chip_1", "chip.n.04_1"))], [lit])
    assert audit.classify(r, OBJECTS) == ("plan_misses_goal", lit)
    # the rag is used but the sink never: still no reading of the plan reaches the sink
    r = row([step("grab", ("rag", "rag.n.01_1"))], [lit])
    assert audit.classify(r, OBJECTS) == ("plan_misses_goal", lit)
    # the rag is named but grounded to nothing: grounding
    sink = step("walk_to", ("sink", "sink.n.01_1"))
    r = row([sink, step("grab", ("rag", None))], [lit])
    assert audit.classify(r, OBJECTS) == ("grounding", lit)
    # an unknown verb on the rag: parse
    r = row([sink, step("fling", ("rag", "rag.n.01_1"), known=False)], [lit])
    assert audit.classify(r, OBJECTS) == ("parse", lit)
    # acted on, all parsed and grounded, still false: semantics
    r = row([step("grab", ("rag", "rag.n.01_1")), step("place_next_to", ("sink", "sink.n.01_1"))],
            [lit])
    assert audit.classify(r, OBJECTS) == ("semantics", lit)
    # both chips into carton 1, named so: carton 2 is never acted on, the plan misses the goal
    lit2 = "(inside chip.n.04_2 carton.n.02_2)"
    r = row([step("grab", ("chip_2", "chip.n.04_2")),
             step("place_inside", ("carton_1", "carton.n.02_1"))], [lit2])
    assert audit.classify(r, OBJECTS) == ("plan_misses_goal", lit2)
    # ... but "carton" without an index names every carton: the grounder chose carton 1
    r = row([step("grab", ("chip_2", "chip.n.04_2")),
             step("place_inside", ("carton", "carton.n.02_1"))], [lit2])
    assert audit.classify(r, OBJECTS) == ("grounding", lit2)


def test_a_plan_acting_on_fewer_instances_than_the_goal_counts_misses_it():
    lit = "(forall (?chip.n.04 - chip.n.04) (inside ?chip.n.04 carton.n.02_1))"
    assert audit.needed_counts(lit, OBJECTS) == {"chip.n.04": 2}
    pairs = ("(forpairs (?chip.n.04 - chip.n.04) (?carton.n.02 - carton.n.02) "
             "(inside ?chip.n.04 ?carton.n.02))")
    assert audit.needed_counts(pairs, OBJECTS) == {"chip.n.04": 2, "carton.n.02": 2}
    assert audit.needed_counts("(forn 1 (?chip.n.04 - chip.n.04) (inside ?chip.n.04 "
                               "carton.n.02_1))", OBJECTS) == {"chip.n.04": 1}
    one_chip = [step("grab", ("chip", "chip.n.04_1")),
                step("place_inside", ("carton", "carton.n.02_1"))]
    # "chip" names every chip, yet the plan moves one of two: it misses the goal, no grounding
    # or semantics fix would make it move the second
    assert audit.classify(row(one_chip, [lit]), OBJECTS) == ("plan_misses_goal", lit)
    # both chips acted on (or one plural step over them): the count is no verdict
    both = one_chip + [step("grab", ("chip_2", "chip.n.04_2"))]
    assert audit.classify(row(both, [lit]), OBJECTS) == ("semantics", lit)
    plural = [{"verb": "grab", "known": True, "args": [
        {"arg": "chips", "instance": "chip.n.04_1", "how": "lemma+plural",
         "group": ["chip.n.04_1", "chip.n.04_2"]}]},
        step("place_inside", ("carton", "carton.n.02_1"))]
    assert audit.classify(row(plural, [lit]), OBJECTS) == ("semantics", lit)
    # an argument that matched nothing may be the missing chip: grounding, not a verdict
    typo = one_chip + [step("grab", ("chp_2", None))]
    assert audit.classify(row(typo, [lit]), OBJECTS) == ("grounding", lit)
