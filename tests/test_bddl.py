"""The BDDL module: parsing, recorded repairs, clear errors, agreement with StanfordVL's bddl."""

from __future__ import annotations

import glob

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gala_core.data.bddl import And, Atom, Not, Quantifier, atoms, load_problem, parse_problem
from gala_core.errors import BddlError

GOOD = """
(define (problem demo_0)
  (:domain igibson)
  (:objects cookie.n.01_1 cookie.n.01_2 - cookie.n.01
            table.n.02_1 - table.n.02 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
  (:init (burnt cookie.n.01_1) (ontop cookie.n.01_1 table.n.02_1)
         (ontop cookie.n.01_2 table.n.02_1) (not (open table.n.02_1))
         (inroom table.n.02_1 kitchen) (onfloor agent.n.01_1 floor.n.01_1))
  (:goal (and (forall (?cookie.n.01 - cookie.n.01) (ontop ?cookie.n.01 ?table.n.02_1))
              (not (burnt ?cookie.n.01_2))))
)
"""


def test_parses_objects_init_goal():
    p = parse_problem(GOOD, "demo.bddl")
    assert p.name == "demo_0"
    assert p.objects["cookie.n.01_2"] == "cookie.n.01"
    assert p.rooms == {"table.n.02_1": "kitchen"}
    negated = [lit for lit in p.init if not lit.positive]
    assert [str(lit.atom) for lit in negated] == ["(open table.n.02_1)"]
    assert isinstance(p.goal, And)
    q = p.goal.children[0]
    assert isinstance(q, Quantifier) and q.variables == (("?cookie.n.01", "cookie.n.01"),)
    assert q.body == Atom("ontop", ("?cookie.n.01", "table.n.02_1"))  # ground ?x_1 -> instance
    assert p.goal.children[1] == Not(Atom("burnt", ("cookie.n.01_2",)))
    assert p.warnings == []
    assert [o.label for o in p.scene_objects()] == ["cookie", "cookie", "table"]


def test_repairs_variable_suffix_inside_quantifier():
    text = GOOD.replace("(ontop ?cookie.n.01 ?table.n.02_1)", "(ontop ?cookie.n.01_1 ?table.n.02_1)")
    p = parse_problem(text, "demo.bddl")
    assert p.goal.children[0].body.args[0] == "?cookie.n.01"
    assert any("?cookie.n.01_1" in w and "variable" in w for w in p.warnings)


def test_repairs_underscore_synset_and_undeclared_instance():
    text = GOOD.replace("cookie.n.01_2 - cookie.n.01", "cookie_n.01_2 - cookie.n.01").replace(
        "(burnt cookie.n.01_1)", "(burnt cookie.n.01_1) (dusty bowl.n.01_1)")
    p = parse_problem(text, "demo.bddl")
    assert "cookie.n.01_2" in p.objects and p.objects["bowl.n.01_1"] == "bowl.n.01"
    assert any("cookie_n.01_2" in w for w in p.warnings)
    assert any("bowl.n.01_1" in w and "not declared" in w for w in p.warnings)


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda t: t.replace("(burnt cookie.n.01_1)", "(burnt cookie.n.01_1"), "never closed"),
        (lambda t: t + ")", "unbalanced"),
        (lambda t: t.replace("(and (forall", "(both (forall"), "both"),
        (lambda t: t.replace("(burnt cookie.n.01_1)", "(burnt cookie)"), "'cookie'"),
        (lambda t: t.replace("(not (burnt ?cookie.n.01_2))", "(not (burnt ?cookie.n.01))"),
         "not bound"),
        (lambda t: t.replace("(:init", "(:inits"), ":inits"),
        (lambda t: "", "empty"),
    ],
)
def test_errors_name_file_and_term(mutate, needle):
    with pytest.raises(BddlError) as info:
        parse_problem(mutate(GOOD), "bad/problem0.bddl")
    message = str(info.value)
    assert message.startswith("bad/problem0.bddl")
    assert needle in message


def test_missing_file_is_a_bddl_error(tmp_path):
    with pytest.raises(BddlError, match="cannot read"):
        load_problem(tmp_path / "nope.bddl")


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="()?-_. abcn0123456789\n;:", max_size=200))
def test_parser_never_crashes_on_arbitrary_text(text):
    try:
        parse_problem(text, "fuzz.bddl")
    except BddlError as exc:
        assert str(exc).startswith("fuzz.bddl")


_name = st.sampled_from(["cup", "plate", "box"])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(_name, st.integers(1, 3), st.sampled_from(["dusty", "stained"])),
                min_size=1, max_size=8))
def test_roundtrip_generated_init(facts):
    objects = sorted({f"{n}.n.01_{k}" for n, k, _ in facts})
    decl = " ".join(f"{o} - {o.rsplit('_', 1)[0]}" for o in objects)
    init = " ".join(f"({p} {n}.n.01_{k})" for n, k, p in facts)
    text = (f"(define (problem g) (:domain igibson) (:objects {decl}) (:init {init}) "
            f"(:goal (and {init})))")
    p = parse_problem(text)
    assert [str(lit.atom) for lit in p.init] == [f"({pr} {n}.n.01_{k})" for n, k, pr in facts]
    assert [str(a) for a in atoms(p.goal)] == [str(lit.atom) for lit in p.init]
    assert p.warnings == []


def test_shipped_problems(actplan_root):
    files = sorted(glob.glob(str(actplan_root / "bddl/activity_definitions/*/problem*.bddl")))
    assert len(files) >= 100
    failures = {}
    for f in files:
        try:
            load_problem(f)
        except BddlError as exc:
            failures[f] = str(exc)
    # Known upstream errors that cannot be repaired unambiguously are rejected, with position.
    assert all("line " in msg for msg in failures.values())
    assert len(failures) <= 5, failures
    p = load_problem(actplan_root / "bddl/activity_definitions/re-shelving_library_books/problem0.bddl")
    assert "plaything.n.01_2" in p.objects and any("plaything_n.01" in w for w in p.warnings)


def test_agrees_with_stanfordvl_bddl(actplan_root):
    from bddl import parsing

    files = sorted(glob.glob(str(actplan_root / "bddl/activity_definitions/*/problem*.bddl")))
    compared = 0
    for f in files:
        text = open(f, encoding="utf-8").read()
        try:
            ours = parse_problem(text, f)
        except BddlError:
            continue
        if ours.warnings:
            continue  # repaired: the upstream package keeps the typo
        _, objects, init, _goal = parsing.parse_problem("x", 0, "igibson", predefined_problem=text)
        theirs = {inst: cat for cat, insts in objects.items() for inst in insts}
        assert ours.objects == theirs, f
        their_init = sorted(" ".join(x if isinstance(x, str) else " ".join(x) for x in fact)
                            for fact in init)
        our_init = sorted((("" if lit.positive else "not ") +
                           " ".join((lit.atom.predicate, *lit.atom.args))) for lit in ours.init)
        assert our_init == their_init, f
        compared += 1
    assert compared >= 100
