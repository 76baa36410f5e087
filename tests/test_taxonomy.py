"""Abilities and aliases read from the installed bddl package's taxonomy
(gala_core/data/taxonomy.py), and the simulator and grounder reading them."""

from __future__ import annotations

import pytest

from gala_core.data import taxonomy
from gala_core.data.bddl import parse_problem
from gala_core.evaluation.grounding import Grounder
from gala_core.evaluation.simulator import _affords, simulate
from tests.support.conf import sim_config


def test_abilities_of_generic_synsets_come_from_the_package():
    assert taxonomy.taxonomy_path().name == "output_hierarchy_properties.json"
    assert taxonomy.has_ability("knife.n.01", "slicer")
    assert not taxonomy.has_ability("apple.n.01", "slicer")
    assert taxonomy.has_ability("cabinet.n.01", "openable")
    assert taxonomy.has_ability("stove.n.01", "toggleable")
    assert taxonomy.has_ability("stove.n.01", "heat_source")
    assert taxonomy.has_ability("sink.n.01", "water_source")
    assert not taxonomy.has_ability("bathtub.n.01", "water_source")
    assert taxonomy.has_ability("electric_refrigerator.n.01", "cold_source")
    assert taxonomy.ancestors("carving_knife.n.01")[0] == "knife.n.01"


def test_a_cleaning_tool_wipes_and_is_not_worn_a_container_or_furniture():
    for tool in ("rag.n.01", "dishtowel.n.01", "scrub_brush.n.01", "broom.n.01", "soap.n.01"):
        assert taxonomy.is_cleaning_tool(tool), tool
    # particleRemover in BEHAVIOR's physics, but nothing a plan cleans with
    for thing in ("sock.n.01", "backpack.n.01", "sofa.n.01", "knife.n.01", "apple.n.01"):
        assert not taxonomy.is_cleaning_tool(thing), thing


def test_aliases_are_the_categories_that_model_a_synset():
    assert "fridge" in taxonomy.aliases("electric_refrigerator.n.01")
    assert taxonomy.aliases("stove.n.01") == ("burner",)
    assert taxonomy.aliases("no_such_thing.n.01") == ()
    assert not taxonomy.covers("no_such_thing.n.01")


def test_the_simulator_and_grounder_read_the_taxonomy():
    # covered: the taxonomy decides (no lemma word says a carving knife slices)
    assert _affords("carving_knife.n.01", "slicer") and not _affords("sock.n.01", "cleaning_tool")
    # not covered: the lemma words of the fallback
    assert not taxonomy.covers("wiping_cloth.n.01") and _affords("wiping_cloth.n.01", "cleaning_tool")
    text = ("(define (problem t) (:domain igibson) (:objects "
            "electric_refrigerator.n.01_1 - electric_refrigerator.n.01 apple.n.01_1 - apple.n.01 "
            "carving_knife.n.01_1 - carving_knife.n.01 floor.n.01_1 - floor.n.01 "
            "agent.n.01_1 - agent.n.01) (:init (onfloor apple.n.01_1 floor.n.01_1) "
            "(onfloor carving_knife.n.01_1 floor.n.01_1) "
            "(inroom electric_refrigerator.n.01_1 kitchen) (inroom floor.n.01_1 kitchen) "
            "(onfloor agent.n.01_1 floor.n.01_1)) (:goal (and (sliced apple.n.01_1) "
            "(inside apple.n.01_1 electric_refrigerator.n.01_1))))")
    p = parse_problem(text, "test")
    g = Grounder(p)
    assert g.resolve("fridge").instance == "electric_refrigerator.n.01_1"
    assert g.resolve("fridge").how == "lemma"
    plan = ["walk_to(floor)", "grab(carving_knife)", "slice(apple, carving_knife)",
            "grab(apple)", "walk_to(fridge)", "open(fridge)", "place_inside(fridge, apple)"]
    r = simulate(p, plan, config=sim_config(slice_needs_tool=True))
    assert all(r.executable), r.first_failure
    assert r.goal_satisfied
    # the taxonomy makes the fridge openable: with no (open x) fact it starts closed
    shut = simulate(p, [s for s in plan if not s.startswith("open(")],
                    config=sim_config(slice_needs_tool=True))
    assert shut.first_failure == (5, "electric_refrigerator.n.01_1 is closed")


def test_a_missing_taxonomy_is_a_clear_error(monkeypatch, tmp_path):
    import bddl

    monkeypatch.setattr(bddl, "__file__", str(tmp_path / "__init__.py"))
    taxonomy._load.cache_clear()
    try:
        with pytest.raises(taxonomy.TaxonomyError, match="no taxonomy file"):
            taxonomy.covers("knife.n.01")
    finally:
        monkeypatch.undo()
        taxonomy._load.cache_clear()
    assert taxonomy.covers("knife.n.01")
