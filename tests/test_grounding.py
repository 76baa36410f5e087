"""Grounding free-text arguments to BDDL instances (real ActPlan-1K problems)."""

from __future__ import annotations

import pytest

from gala_core.data.bddl import load_problem
from gala_core.evaluation.grounding import Grounder, normalise_text, singular
from gala_core.evaluation.simulator import WorldState, simulate
from tests.support.conf import sim_config


@pytest.fixture(scope="session")
def embedder():
    from gala_core.embeddings import shared_embedder

    return shared_embedder()


@pytest.fixture(scope="session")
def groceries(actplan_root):
    return load_problem(actplan_root / "bddl/activity_definitions/sorting_groceries/problem0.bddl")


@pytest.fixture(scope="session")
def baskets(actplan_root):
    return load_problem(actplan_root / "bddl/activity_definitions/assembling_gift_baskets/problem0.bddl")


def test_text_helpers():
    assert normalise_text(" The Dining-Room Table ") == "dining_room_table"
    assert singular("cookies") == "cookie" and singular("boxes") == "box" and singular("glass") == "glass"


def test_names_indices_and_rooms(groceries, embedder):
    g = Grounder(groceries, embedder=embedder, threshold=0.6)
    assert g.resolve("cabinet.n.01_1").instance == "cabinet.n.01_1"
    assert g.resolve("cabinet_1").instance == "cabinet.n.01_1"
    assert g.resolve("cabinet1").instance == "cabinet.n.01_1"
    assert g.resolve("orange_3").instance == "orange.n.01_3"
    for text in ("electric_refrigerator", "refrigerator", "refrigerator.n.01", "fridge"):
        assert g.resolve(text).instance == "electric_refrigerator.n.01_1", text
    room = g.resolve("kitchen")
    assert room.is_room and room.instance == "kitchen" and room.how == "room"
    assert g.resolve("carrots").instance == "carrot.n.03_1"


def test_unresolvable_gives_none_with_reason(groceries, embedder):
    g = Grounder(groceries, embedder=embedder, threshold=0.6)
    r = g.resolve("spaceship")
    assert r.instance is None and "no category" in r.reason
    assert g.resolve("").instance is None
    # the threshold is a real parameter: a permissive one grounds everything
    assert Grounder(groceries, embedder=embedder, threshold=-1.0).resolve("spaceship").instance


def test_relational_references_use_the_state(baskets, groceries):
    g = Grounder(groceries)
    st = WorldState.from_problem(groceries)
    r = g.resolve("bread_on_countertop", st, role="grab")
    assert r.instance == "bread.n.01_1" and "+rel" in r.how
    cookies_table = [lit.atom.args[1] for lit in baskets.init
                     if lit.atom.predicate == "ontop" and lit.atom.args[0].startswith("cookie")][0]
    gb = Grounder(baskets)
    r = gb.resolve("table_with_cookies", WorldState.from_problem(baskets), role="any")
    assert r.instance == cookies_table and r.how.endswith("+rel")


def test_nearest_free_instance_is_deterministic_and_skips_placed(baskets):
    plan = ["walk_to(table_with_cookies)", "grab(cookie)", "walk_to(basket_1)",
            "place_inside(basket_1, cookie)", "walk_to(table_with_cookies)", "grab(cookie)"]
    r1 = simulate(baskets, plan, config=sim_config())
    r2 = simulate(baskets, plan, config=sim_config())
    assert r1.trace == r2.trace
    first = r1.trace[1]["args"][0]["instance"]
    second = r1.trace[5]["args"][0]["instance"]
    assert first.startswith("cookie.n.01_") and second.startswith("cookie.n.01_")
    assert first != second, "a cookie already placed in a basket is not grabbed again"
    assert "nearest-free" in r1.trace[5]["args"][0]["how"]


def test_indexed_relational_references(baskets):
    """``HEAD_k_<rel>_OTHER``: the index picks the head's k-th instance; a missing index falls
    back to the relation; a trailing index belongs to OTHER when OTHER has that instance."""
    g = Grounder(baskets)
    st = WorldState.from_problem(baskets)
    r = g.resolve("basket_2_on_floor", st, role="target")
    assert r.instance == "basket.n.01_2" and r.how.endswith("+index")
    r = g.resolve("basket_9_on_floor", st, role="target")  # no basket 9: the relation decides
    assert r.instance.startswith("basket.n.01_") and "+rel" in r.how
    assert "+rel-unmet" not in r.how
    cheese_table = next(lit.atom.args[1] for lit in baskets.init
                        if lit.atom.predicate == "ontop" and lit.atom.args[0] == "cheese.n.01_1")
    other_table = next(t for t in ("table.n.02_1", "table.n.02_2") if t != cheese_table)
    k = cheese_table.rsplit("_", 1)[1]
    r = g.resolve(f"cheese_on_table_{k}", st, role="grab")  # table k exists: OTHER's index
    assert r.instance.startswith("cheese.n.01_") and r.how.endswith("+rel+nearest-free")
    r = g.resolve(f"cheese_on_table_{other_table.rsplit('_', 1)[1]}", st, role="grab")
    assert "+rel-unmet" in r.how  # no cheese on the other table: the relation is dropped
    r = g.resolve("cheese_on_table_3", st, role="grab")  # no table 3: the cheese's index
    assert r.instance == "cheese.n.01_3"
