"""The intended reading (gala_core/evaluation/intended.py): one test per rule of
docs/simulator.md's "The intended reading", each on a small BDDL problem, each also showing
that the strict reading is unchanged (the rule belongs to the new reading only)."""

from __future__ import annotations

import pytest

from gala_core.data.bddl import parse_problem
from gala_core.evaluation.goals import goal_holds_renamed
from gala_core.evaluation.intended import (
    interchangeable,
    letter_index,
    receptacles,
    room_alias,
    state_filter,
    surface_or_container,
)
from gala_core.evaluation.simulator import simulate
from tests.support.conf import sim_config

# These problems leave their cartons' and dishwashers' open state unsaid and test naming and
# argument rules, not opening: containers start open here (test_simulator covers the
# default, closed_default: openable).
INTENDED = sim_config(reading="intended", closed_default="explicit")
STRICT = sim_config(reading="strict", closed_default="explicit")
FAITHFUL = sim_config(reading="faithful", closed_default="explicit")


def problem(objects: str, init: str, goal: str):
    text = (f"(define (problem t) (:domain igibson) (:objects {objects} "
            "floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01) "
            f"(:init {init} (inroom floor.n.01_1 living_room) (onfloor agent.n.01_1 floor.n.01_1)) "
            f"(:goal (and {goal})))")
    return parse_problem(text, "test")


def instances(result, step):
    return [a["instance"] for a in result.trace[step]["args"]]


@pytest.fixture()
def books():
    """Books 1-3 on the floor, books 4-5 on the shelf; all into the carton."""
    return problem(
        "book.n.02_1 book.n.02_2 book.n.02_3 book.n.02_4 book.n.02_5 - book.n.02 "
        "shelf.n.01_1 - shelf.n.01 carton.n.02_1 - carton.n.02",
        "(onfloor book.n.02_1 floor.n.01_1) (onfloor book.n.02_2 floor.n.01_1) "
        "(onfloor book.n.02_3 floor.n.01_1) (ontop book.n.02_4 shelf.n.01_1) "
        "(ontop book.n.02_5 shelf.n.01_1) (onfloor carton.n.02_1 floor.n.01_1) "
        "(inroom shelf.n.01_1 living_room)",
        "(forall (?book.n.02 - book.n.02) (inside ?book.n.02 ?carton.n.02_1))")


def test_an_indexed_relation_counts_the_related_ones_and_a_name_keeps_its_instance(books):
    plan = ["walk_to(shelf)", "grab(book_on_shelf_1)", "grab(book_on_shelf_2)",
            "walk_to(carton)", "place_inside(carton, book_on_shelf_1)",
            "place_inside(carton, book_on_shelf_2)", "walk_to(floor)"]
    plan += [f"grab(book_on_floor_{k})" for k in (1, 2, 3)]
    plan += ["walk_to(carton)"] + [f"place_inside(carton, book_on_floor_{k})" for k in (1, 2, 3)]
    r = simulate(books, plan, config=INTENDED)
    assert instances(r, 1) == ["book.n.02_4"] and instances(r, 2) == ["book.n.02_5"]
    # later steps name the book as it was named when grabbed, though it left the shelf
    assert instances(r, 5)[0] == "book.n.02_5" and r.trace[5]["args"][0]["how"] == "bound-name"
    assert r.goal_satisfied and all(r.executable)
    strict = simulate(books, plan, config=STRICT)
    # strict counts the books on the shelf at the start too (issue 30: book 1 is on the floor,
    # so the plan numbers the shelf's books), without the intended reading's bound names
    assert [instances(strict, i)[0] for i in (1, 2, 4, 5)] == [
        "book.n.02_4", "book.n.02_5", "book.n.02_4", "book.n.02_5"]
    assert strict.trace[5]["args"][0]["how"] != "bound-name" and strict.goal_satisfied


def test_a_state_word_with_an_index_counts_the_instances_in_that_state():
    p = problem("shoe.n.01_1 shoe.n.01_2 shoe.n.01_3 - shoe.n.01 rag.n.01_1 - rag.n.01",
                "(stained shoe.n.01_1) (dusty shoe.n.01_2) (dusty shoe.n.01_3) "
                "(onfloor shoe.n.01_1 floor.n.01_1) (onfloor shoe.n.01_2 floor.n.01_1) "
                "(onfloor shoe.n.01_3 floor.n.01_1) (onfloor rag.n.01_1 floor.n.01_1)",
                "(forall (?shoe.n.01 - shoe.n.01) (not (dusty ?shoe.n.01)))")
    assert state_filter("dusty_shoe_2", p) == ("dusty",)
    assert state_filter("soaked_rag", p) == ()  # no instance is soaked at :init
    plan = ["walk_to(floor)", "grab(rag)", "clean(dusty_shoe_1, rag)", "clean(dusty_shoe_2, rag)"]
    r = simulate(p, plan, config=INTENDED)
    assert instances(r, 2)[0] == "shoe.n.01_2" and instances(r, 3)[0] == "shoe.n.01_3"
    assert r.goal_satisfied
    assert not simulate(p, plan, config=STRICT).goal_satisfied  # strictly, dusty_shoe_2 is shoe 2 again


def test_a_compound_name_is_the_thing_where_it_is_and_a_plural_head_all_of_them():
    p = problem("sock.n.01_1 sock.n.01_2 - sock.n.01 sofa.n.01_1 - sofa.n.01 "
                "walker.n.01_1 walker.n.01_2 - walker.n.01 table.n.02_1 - table.n.02",
                "(ontop sock.n.01_1 sofa.n.01_1) (onfloor sock.n.01_2 floor.n.01_1) "
                "(onfloor walker.n.01_1 floor.n.01_1) (onfloor walker.n.01_2 floor.n.01_1) "
                "(inroom sofa.n.01_1 living_room) (inroom table.n.02_1 living_room)",
                "(ontop sock.n.01_2 table.n.02_1) (ontop walker.n.01_1 table.n.02_1) "
                "(ontop walker.n.01_2 table.n.02_1)")
    plan = ["walk_to(floor)", "grab(sock_floor)", "grab(walkers_on_floor)", "walk_to(table)",
            "place_on_top(table, sock_floor)", "place_on_top(table, walkers_on_floor)"]
    r = simulate(p, plan, config=INTENDED)
    assert instances(r, 1) == ["sock.n.01_2"]
    assert r.trace[2]["args"][0]["group"] == ["walker.n.01_1", "walker.n.01_2"]
    assert r.goal_satisfied, r.unsatisfied
    strict = simulate(p, plan, config=STRICT)
    assert instances(strict, 1) == ["floor.n.01_1"] and not strict.goal_satisfied


def test_room_words_letters_and_one_word_rooms_name_instances():
    assert room_alias("dining_table", ["dining_room", "kitchen"]) == ("dining_room", "table")
    assert room_alias("pop1_livingroom", ["living_room"]) == ("living_room", "pop1")
    assert room_alias("dining_room_table", ["dining_room"]) == (None, "dining_room_table")
    assert letter_index("carton_b") == "carton_2" and letter_index("vitamin_k") is None
    p = problem("table.n.02_1 table.n.02_2 - table.n.02 cup.n.01_1 - cup.n.01 "
                "carton.n.02_1 carton.n.02_2 - carton.n.02",
                "(ontop cup.n.01_1 table.n.02_1) (inroom table.n.02_1 kitchen) "
                "(inroom table.n.02_2 dining_room) (onfloor carton.n.02_1 floor.n.01_1) "
                "(onfloor carton.n.02_2 floor.n.01_1)",
                "(ontop cup.n.01_1 table.n.02_2) (open carton.n.02_2)")
    plan = ["walk_to(table)", "grab(cup)", "walk_to(dining_table)",
            "place_on_top(dining_table, cup)", "walk_to(carton_b)", "open(carton_b)"]
    r = simulate(p, plan, config=INTENDED)
    assert instances(r, 2) == ["table.n.02_2"] and instances(r, 5) == ["carton.n.02_2"]
    assert r.goal_satisfied
    assert not simulate(p, plan, config=STRICT).goal_satisfied


def test_argument_roles_tool_and_container_by_kind():
    p = problem("shoe.n.01_1 - shoe.n.01 rag.n.01_1 - rag.n.01 book.n.02_1 - book.n.02 "
                "carton.n.02_1 - carton.n.02",
                "(stained shoe.n.01_1) (onfloor shoe.n.01_1 floor.n.01_1) "
                "(onfloor rag.n.01_1 floor.n.01_1) (onfloor book.n.02_1 floor.n.01_1) "
                "(onfloor carton.n.02_1 floor.n.01_1)",
                "(not (stained shoe.n.01_1)) (inside book.n.02_1 carton.n.02_1)")
    assert receptacles(p) == {"carton.n.02_1"}
    # both in hand: the rag is the tool, the carton the container, whatever the order
    plan = ["walk_to(floor)", "grab(shoe)", "grab(rag)", "clean(shoe, rag)", "grab(carton)",
            "grab(book)", "place_inside(book, carton)"]
    r = simulate(p, plan, config=INTENDED)
    assert instances(r, 3) == ["shoe.n.01_1", "rag.n.01_1"]
    assert instances(r, 6) == ["book.n.02_1", "carton.n.02_1"]
    assert r.goal_satisfied
    strict = simulate(p, plan, config=STRICT)
    # the tool of a tool verb is the taxonomy's tool under every reading (issue 30); the
    # container by kind stays the intended reading's: strict puts the carton in the book
    assert instances(strict, 3) == ["shoe.n.01_1", "rag.n.01_1"]
    assert instances(strict, 6) == ["carton.n.02_1", "book.n.02_1"]
    assert not strict.goal_satisfied


def test_a_surface_takes_things_on_it_a_container_in_it():
    p = problem("plate.n.04_1 - plate.n.04 apple.n.01_1 - apple.n.01 basket.n.01_1 - basket.n.01 "
                "bow.n.08_1 - bow.n.08",
                "(onfloor plate.n.04_1 floor.n.01_1) (onfloor apple.n.01_1 floor.n.01_1) "
                "(onfloor basket.n.01_1 floor.n.01_1) (onfloor bow.n.08_1 floor.n.01_1)",
                "(ontop apple.n.01_1 plate.n.04_1) (inside bow.n.08_1 basket.n.01_1)")
    assert surface_or_container(p) == {"plate.n.04": "ontop", "basket.n.01": "inside"}
    plan = ["walk_to(floor)", "grab(apple)", "place_inside(plate, apple)", "grab(bow)",
            "place_on_top(basket, bow)"]
    r = simulate(p, plan, config=INTENDED)
    assert ("ontop", "apple.n.01_1", "plate.n.04_1") in r.final_state.facts
    assert r.goal_satisfied
    assert not simulate(p, plan, config=STRICT).goal_satisfied


@pytest.fixture()
def kitchen():
    return problem(
        "sink.n.01_1 - sink.n.01 rag.n.01_1 - rag.n.01 dishwasher.n.01_1 - dishwasher.n.01 "
        "plate.n.04_1 - plate.n.04 knife.n.01_1 - knife.n.01 peach.n.03_1 - peach.n.03 "
        "countertop.n.01_1 - countertop.n.01",
        "(inroom sink.n.01_1 kitchen) (inroom dishwasher.n.01_1 kitchen) "
        "(inroom countertop.n.01_1 kitchen) (ontop rag.n.01_1 countertop.n.01_1) "
        "(ontop plate.n.04_1 countertop.n.01_1) (stained plate.n.04_1) "
        "(ontop knife.n.01_1 countertop.n.01_1) (ontop peach.n.03_1 countertop.n.01_1)",
        "(soaked rag.n.01_1) (not (stained plate.n.04_1)) (sliced peach.n.03_1)")


def test_appliances_and_tools_have_their_written_effects(kitchen):
    plan = ["walk_to(countertop)", "grab(rag)", "walk_to(sink)", "place_inside(sink, rag)",
            "open(sink)", "close(sink)", "walk_to(countertop)", "grab(plate)",
            "walk_to(dishwasher)", "place_inside(dishwasher, plate)", "switch_on(dishwasher)",
            "walk_to(countertop)", "grab(knife)", "place_on_top(peach, knife)"]
    r = simulate(kitchen, plan, config=INTENDED)
    assert all(r.executable), r.first_failure
    f = r.final_state.facts
    assert ("soaked", "rag.n.01_1") in f  # opening the tap ran the water
    assert ("toggled_on", "sink.n.01_1") not in f  # closing it stopped the water
    assert ("stained", "plate.n.04_1") not in f  # the dishwasher washed the plate
    assert ("sliced", "peach.n.03_1") in f  # a knife laid on the peach cut it
    assert r.goal_satisfied
    strict = simulate(kitchen, plan, config=STRICT)
    assert strict.unsatisfied == ["(soaked rag.n.01_1)", "(not (stained plate.n.04_1))",
                                  "(sliced peach.n.03_1)"]


def test_under_a_walked_to_place_and_a_target_in_the_verb():
    p = problem("modem.n.01_1 - modem.n.01 table.n.02_1 - table.n.02",
                "(ontop modem.n.01_1 table.n.02_1) (inroom table.n.02_1 living_room)",
                "(under modem.n.01_1 table.n.02_1)")
    for plan in (["walk_to(table)", "grab(modem)", "walk_to(floor_under_table)",
                  "place_on_top(floor, modem)"],
                 ["walk_to(table)", "grab(modem)", "walk_to(floor)", "place_under_table(modem)"]):
        r = simulate(p, plan, config=INTENDED)
        assert r.goal_satisfied, (plan, r.trace)
        assert not simulate(p, plan, config=STRICT).goal_satisfied


def test_a_thing_by_a_piece_of_furniture_is_in_its_room():
    p = problem("teapot.n.01_1 - teapot.n.01 cabinet.n.01_1 - cabinet.n.01 "
                "stove.n.01_1 - stove.n.01",
                "(inside teapot.n.01_1 cabinet.n.01_1) (inroom cabinet.n.01_1 kitchen) "
                "(inroom stove.n.01_1 kitchen)",
                "(ontop teapot.n.01_1 stove.n.01_1)")
    # the counter is not in the BDDL: the teapot is put down by the cabinet, in the kitchen
    plan = ["walk_to(cabinet)", "grab(teapot)", "place_on_top(counter, teapot)",
            "walk_to(stove)", "grab(teapot)", "place_on_top(stove, teapot)"]
    r = simulate(p, plan, config=INTENDED)
    assert all(r.executable) and r.goal_satisfied
    faithful = simulate(p, plan, config=FAITHFUL)
    assert "not within reach" in faithful.trace[4]["reason"]


def test_interchangeable_instances_may_swap_but_not_across_initial_states():
    seats = problem("seat.n.03_1 seat.n.03_2 - seat.n.03 bed.n.01_1 - bed.n.01 "
                    "window.n.01_1 - window.n.01",
                    "(onfloor seat.n.03_1 floor.n.01_1) (ontop seat.n.03_2 bed.n.01_1) "
                    "(inroom bed.n.01_1 living_room) (inroom window.n.01_1 living_room)",
                    "(touching seat.n.03_1 bed.n.01_1) (nextto seat.n.03_2 window.n.01_1)")
    assert interchangeable(seats) == [("seat.n.03_1", "seat.n.03_2")]
    plan = ["walk_to(seat_on_floor)", "grab(seat_on_floor)", "walk_to(window)",
            "place_on_floor(window, seat_on_floor)"]  # seat 2 stays on the bed
    r = simulate(seats, plan, config=INTENDED)
    assert r.goal_satisfied
    assert not simulate(seats, plan, config=FAITHFUL).goal_satisfied
    plates = problem("plate.n.04_1 plate.n.04_2 - plate.n.04",
                     "(stained plate.n.04_1) (onfloor plate.n.04_1 floor.n.01_1) "
                     "(onfloor plate.n.04_2 floor.n.01_1)",
                     "(not (stained plate.n.04_1)) (not (stained plate.n.04_2))")
    assert interchangeable(plates) == []  # a clean plate never stands in for the stained one
    assert not simulate(plates, [], config=INTENDED).goal_satisfied


def test_renaming_search_is_bounded_and_exact():
    from gala_core.data.bddl import Atom

    p = problem("cup.n.01_1 cup.n.01_2 cup.n.01_3 - cup.n.01 box.n.01_1 - box.n.01",
                "(onfloor cup.n.01_1 floor.n.01_1) (onfloor cup.n.01_2 floor.n.01_1) "
                "(onfloor cup.n.01_3 floor.n.01_1) (onfloor box.n.01_1 floor.n.01_1)",
                "(inside cup.n.01_1 box.n.01_1) (inside cup.n.01_2 box.n.01_1) "
                "(nextto cup.n.01_1 cup.n.01_3)")
    groups = interchangeable(p)
    inside = {("cup.n.01_2", "box.n.01_1"), ("cup.n.01_3", "box.n.01_1")}

    def holds(atom: Atom) -> bool:
        if atom.predicate == "inside":
            return tuple(atom.args) in inside
        return set(atom.args) == {"cup.n.01_2", "cup.n.01_1"}  # only cups 1 and 2 side by side

    assert goal_holds_renamed(p.goal, p.objects, holds, groups)  # 1->2, 2->3, 3->1
    assert not goal_holds_renamed(p.goal, p.objects, holds, groups, budget=1)
    inside.discard(("cup.n.01_3", "box.n.01_1"))
    assert not goal_holds_renamed(p.goal, p.objects, holds, groups)
