"""Goal evaluation: quantifier semantics, matching, property tests against brute force."""

from __future__ import annotations

import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from gala_core.data.bddl import And, Atom, Imply, Not, Or, Quantifier, parse_problem
from gala_core.evaluation.goals import goal_holds, max_bipartite_matching


def _objects(na, nb):
    objs = {f"a.n.01_{i}": "a.n.01" for i in range(1, na + 1)}
    objs.update({f"b.n.01_{j}": "b.n.01" for j in range(1, nb + 1)})
    return objs


def _holds_from(facts):
    return lambda atom: (atom.predicate, *atom.args) in facts


BODY = Atom("inside", ("?a.n.01", "?b.n.01"))
PAIRS = (("?a.n.01", "a.n.01"), ("?b.n.01", "b.n.01"))


def test_forpairs_needs_perfect_matching_not_just_coverage():
    objs = _objects(2, 2)
    # both a's are inside b_1 only: every a has a partner, but no one-to-one matching exists
    facts = {("inside", "a.n.01_1", "b.n.01_1"), ("inside", "a.n.01_2", "b.n.01_1")}
    q = Quantifier("forpairs", PAIRS, BODY)
    assert not goal_holds(q, objs, _holds_from(facts))
    facts.add(("inside", "a.n.01_2", "b.n.01_2"))
    assert goal_holds(q, objs, _holds_from(facts))
    assert goal_holds(Quantifier("fornpairs", PAIRS, BODY, 2), objs, _holds_from(facts))
    assert not goal_holds(Quantifier("fornpairs", PAIRS, BODY, 3), objs, _holds_from(facts))


def test_connectives_and_forn():
    objs = _objects(3, 0)
    facts = {("sliced", "a.n.01_1"), ("sliced", "a.n.01_2")}
    h = _holds_from(facts)
    s = Atom("sliced", ("?a.n.01",))
    v = (("?a.n.01", "a.n.01"),)
    assert goal_holds(Quantifier("forn", v, s, 2), objs, h)
    assert not goal_holds(Quantifier("forn", v, s, 3), objs, h)
    assert not goal_holds(Quantifier("forall", v, s), objs, h)
    assert goal_holds(Quantifier("exists", v, s), objs, h)
    assert goal_holds(Imply(Atom("sliced", ("a.n.01_3",)), Atom("x", ())), objs, h)
    assert goal_holds(Or((Atom("x", ()), Not(Atom("sliced", ("a.n.01_3",))))), objs, h)
    assert not goal_holds(And((s.__class__("sliced", ("a.n.01_1",)), Atom("sliced", ("a.n.01_3",)))), objs, h)


def test_goal_of_parsed_problem():
    text = """(define (problem p) (:domain d)
      (:objects c.n.01_1 c.n.01_2 - c.n.01 box.n.01_1 - box.n.01 agent.n.01_1 - agent.n.01)
      (:init (ontop c.n.01_1 box.n.01_1))
      (:goal (and (forall (?c.n.01 - c.n.01) (inside ?c.n.01 ?box.n.01_1)))))"""
    p = parse_problem(text, "t")
    assert not goal_holds(p.goal, p.objects, _holds_from(set()))
    facts = {("inside", "c.n.01_1", "box.n.01_1"), ("inside", "c.n.01_2", "box.n.01_1")}
    assert goal_holds(p.goal, p.objects, _holds_from(facts))


def _brute_force_forpairs(left, right, ok):
    small, big = (left, right) if len(left) <= len(right) else (right, left)
    for perm in itertools.permutations(big, len(small)):
        pairs = zip(small, perm) if small is left else zip(perm, small)
        if all(ok(x, y) for x, y in pairs):
            return True
    return False


def _brute_max_matching(left, right, ok):
    best = 0
    for k in range(min(len(left), len(right)), 0, -1):
        for subset in itertools.combinations(left, k):
            for perm in itertools.permutations(right, k):
                if all(ok(x, y) for x, y in zip(subset, perm)):
                    return k
    return best


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 4), st.integers(0, 4), st.data())
def test_forpairs_and_fornpairs_agree_with_brute_force(na, nb, data):
    objs = _objects(na, nb)
    left = [f"a.n.01_{i}" for i in range(1, na + 1)]
    right = [f"b.n.01_{j}" for j in range(1, nb + 1)]
    edges = data.draw(st.sets(st.tuples(st.sampled_from(left), st.sampled_from(right)))
                      if left and right else st.just(set()))
    facts = {("inside", a, b) for a, b in edges}
    ok = lambda x, y: ("inside", x, y) in facts  # noqa: E731
    assert goal_holds(Quantifier("forpairs", PAIRS, BODY), objs, _holds_from(facts)) == \
        _brute_force_forpairs(left, right, ok)
    best = _brute_max_matching(left, right, ok)
    for n in range(0, 5):
        assert goal_holds(Quantifier("fornpairs", PAIRS, BODY, n), objs, _holds_from(facts)) == (best >= n)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 6), st.sets(st.integers(1, 6)))
def test_forall_is_not_exists_not_and_forn_monotone(n, true_idx):
    objs = _objects(n, 0)
    facts = {("soaked", f"a.n.01_{i}") for i in true_idx if i <= n}
    h = _holds_from(facts)
    v = (("?a.n.01", "a.n.01"),)
    body = Atom("soaked", ("?a.n.01",))
    assert goal_holds(Quantifier("forall", v, body), objs, h) == \
        (not goal_holds(Quantifier("exists", v, Not(body)), objs, h))
    results = [goal_holds(Quantifier("forn", v, body, k), objs, h) for k in range(0, 8)]
    assert results == sorted(results, reverse=True)  # once false, false for larger k
    assert sum(results) == len(facts) + 1


def test_matching_helper():
    assert max_bipartite_matching({0: [0, 1], 1: [0], 2: [0]}, 3) == 2
    assert max_bipartite_matching({}, 0) == 0
