"""Goal evaluation: does a BDDL ``:goal`` hold in a symbolic state?

Full BEHAVIOR-100 quantifier semantics over the problem's declared instances:

- ``forall`` / ``exists``: over every instance of the variable's category;
- ``forn n``: at least ``n`` instances satisfy the body;
- ``forpairs (?a - A) (?b - B)``: a one-to-one matching between A and B exists in which every
  pair satisfies the body and which covers every instance of the smaller category;
- ``fornpairs n``: a matching of at least ``n`` disjoint satisfying pairs exists;
- ``and`` / ``or`` / ``not`` / ``imply`` as in classical logic.

Matchings are maximum bipartite matchings (augmenting paths, Kuhn's algorithm), never brute force.
Atoms are decided by a caller-supplied ``holds(Atom) -> bool`` on ground atoms, so this module
knows nothing about the simulator's derived predicates.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from gala_core.data.bddl import And, Atom, Formula, Imply, Not, Or, Quantifier

MAX_LITERALS = 20000  # bound on a goal's ground literals (a forpairs over big domains)

Holds = Callable[[Atom], bool]


def max_bipartite_matching(adjacency: Mapping[int, list[int]], n_left: int) -> int:
    """Size of a maximum matching; ``adjacency[i]`` lists the right vertices left ``i`` may take."""
    match_right: dict[int, int] = {}

    def augment(u: int, seen: set[int]) -> bool:
        for v in adjacency.get(u, ()):
            if v in seen:
                continue
            seen.add(v)
            if v not in match_right or augment(match_right[v], seen):
                match_right[v] = u
                return True
        return False

    return sum(1 for u in range(n_left) if augment(u, set()))


def _substitute(formula: Formula, binding: Mapping[str, str]) -> Formula:
    if isinstance(formula, Atom):
        return Atom(formula.predicate, tuple(binding.get(a, a) for a in formula.args))
    if isinstance(formula, Not):
        return Not(_substitute(formula.child, binding))
    if isinstance(formula, And):
        return And(tuple(_substitute(c, binding) for c in formula.children))
    if isinstance(formula, Or):
        return Or(tuple(_substitute(c, binding) for c in formula.children))
    if isinstance(formula, Imply):
        return Imply(_substitute(formula.antecedent, binding),
                     _substitute(formula.consequent, binding))
    if isinstance(formula, Quantifier):
        inner = {k: v for k, v in binding.items() if k not in {var for var, _ in formula.variables}}
        return Quantifier(formula.kind, formula.variables, _substitute(formula.body, inner),
                          formula.n)
    raise TypeError(f"not a formula: {formula!r}")


class GoalEvaluator:
    """Evaluate formulas against ``holds`` with quantifiers ranging over ``objects``.

    ``objects`` maps instance -> category (``BddlProblem.objects``).
    """

    def __init__(self, objects: Mapping[str, str], holds: Holds):
        self.holds = holds
        self.by_category: dict[str, list[str]] = {}
        for inst, cat in objects.items():
            self.by_category.setdefault(cat, []).append(inst)

    def domain(self, category: str) -> list[str]:
        return self.by_category.get(category, [])

    def evaluate(self, formula: Formula, binding: Mapping[str, str] | None = None) -> bool:
        b = dict(binding or {})
        if isinstance(formula, Atom):
            return bool(self.holds(Atom(formula.predicate, tuple(b.get(a, a) for a in formula.args))))
        if isinstance(formula, Not):
            return not self.evaluate(formula.child, b)
        if isinstance(formula, And):
            return all(self.evaluate(c, b) for c in formula.children)
        if isinstance(formula, Or):
            return any(self.evaluate(c, b) for c in formula.children)
        if isinstance(formula, Imply):
            return (not self.evaluate(formula.antecedent, b)) or self.evaluate(formula.consequent, b)
        if isinstance(formula, Quantifier):
            return self._quantifier(formula, b)
        raise TypeError(f"not a formula: {formula!r}")

    def _quantifier(self, q: Quantifier, b: dict[str, str]) -> bool:
        if q.kind in ("forall", "exists", "forn"):
            var, cat = q.variables[0]
            sats = (self.evaluate(q.body, {**b, var: inst}) for inst in self.domain(cat))
            if q.kind == "forall":
                return all(sats)
            if q.kind == "exists":
                return any(sats)
            need = q.n or 0
            if need <= 0:
                return True
            count = 0
            for ok in sats:
                count += ok
                if count >= need:
                    return True
            return False
        if q.kind in ("forpairs", "fornpairs"):
            (va, ca), (vb, cb) = q.variables[0], q.variables[1]
            left, right = self.domain(ca), self.domain(cb)
            adjacency = {
                i: [j for j, y in enumerate(right) if self.evaluate(q.body, {**b, va: x, vb: y})]
                for i, x in enumerate(left)
            }
            size = max_bipartite_matching(adjacency, len(left))
            if q.kind == "forpairs":
                return size >= min(len(left), len(right))
            return size >= (q.n or 0)
        raise ValueError(f"unknown quantifier {q.kind!r}")


def goal_holds(goal: Formula, objects: Mapping[str, str], holds: Holds) -> bool:
    """True when ``goal`` holds; ``objects`` gives the quantifier domains (instance -> category)."""
    return GoalEvaluator(objects, holds).evaluate(goal)


def conjuncts(goal: Formula) -> list[Formula]:
    """Top-level conjuncts of ``goal`` (nested ``and`` flattened)."""
    parts: list[Formula] = []

    def flatten(f: Formula) -> None:
        if isinstance(f, And):
            for c in f.children:
                flatten(c)
        else:
            parts.append(f)

    flatten(goal)
    return parts


def unsatisfied_conjuncts(goal: Formula, objects: Mapping[str, str], holds: Holds) -> list[str]:
    """For a report: the top-level conjuncts of ``goal`` (flattening nested ``and``) that fail."""
    ev = GoalEvaluator(objects, holds)
    return [_render(p) for p in conjuncts(goal) if not ev.evaluate(p)]


def _render(f: Formula) -> str:
    if isinstance(f, Atom):
        return str(f)
    if isinstance(f, Not):
        return f"(not {_render(f.child)})"
    if isinstance(f, And):
        return "(and " + " ".join(_render(c) for c in f.children) + ")"
    if isinstance(f, Or):
        return "(or " + " ".join(_render(c) for c in f.children) + ")"
    if isinstance(f, Imply):
        return f"(imply {_render(f.antecedent)} {_render(f.consequent)})"
    if isinstance(f, Quantifier):
        head = " ".join(f"({v} - {c})" for v, c in f.variables)
        n = f" {f.n}" if f.n is not None else ""
        return f"({f.kind}{n} {head} {_render(f.body)})"
    return repr(f)


def goal_progress(goal: Formula, objects: Mapping[str, str], holds: Holds) -> float:
    """Graded goal satisfaction in [0, 1]: 1.0 exactly when ``goal`` holds.

    ``and`` averages its parts; ``or`` / ``exists`` take the best; ``forall`` averages over
    its bindings; ``forn n`` counts satisfied bindings up to n; ``forpairs`` / ``fornpairs``
    use the size of the best matching. Atoms, negations and implications count 0 or 1.
    A companion of Corr for partial credit (how much of the goal a plan achieved).
    """
    ev = GoalEvaluator(objects, holds)

    def prog(f: Formula, b: dict[str, str]) -> float:
        if isinstance(f, And):
            return sum(prog(c, b) for c in f.children) / len(f.children) if f.children else 1.0
        if isinstance(f, Or):
            return max((prog(c, b) for c in f.children), default=0.0)
        if isinstance(f, Quantifier) and f.kind in ("forall", "exists", "forn"):
            var, cat = f.variables[0]
            scores = [prog(f.body, {**b, var: inst}) for inst in ev.domain(cat)]
            if f.kind == "forall":
                return sum(scores) / len(scores) if scores else 1.0
            if f.kind == "exists":
                return max(scores, default=0.0)
            need = f.n or 0
            return 1.0 if need <= 0 else min(1.0, sum(sorted(scores, reverse=True)[:need]) / need)
        if isinstance(f, Quantifier):
            (va, ca), (vb, cb) = f.variables
            left, right = ev.domain(ca), ev.domain(cb)
            adjacency = {i: [j for j, y in enumerate(right)
                             if ev.evaluate(f.body, {**b, va: x, vb: y})]
                         for i, x in enumerate(left)}
            size = max_bipartite_matching(adjacency, len(left))
            need = min(len(left), len(right)) if f.kind == "forpairs" else (f.n or 0)
            return 1.0 if need <= 0 else min(1.0, size / need)
        return 1.0 if ev.evaluate(f, b) else 0.0

    return prog(goal, {})


def goal_literals(goal: Formula, objects: Mapping[str, str],
                  limit: int = MAX_LITERALS) -> list[tuple[Atom, bool]]:
    """Every ground literal the goal mentions, as (atom, wanted truth), in order, unique.

    Quantifiers range over all instances of their category; ``not`` flips the wanted truth,
    so does the antecedent of ``imply``. ``or`` / ``exists`` keep all alternatives: the
    literals say what the goal is about, not one way to satisfy it.
    """
    by_category: dict[str, list[str]] = {}
    for inst, cat in objects.items():
        by_category.setdefault(cat, []).append(inst)
    out: dict[tuple[Atom, bool], None] = {}

    def walk(f: Formula, b: dict[str, str], want: bool) -> None:
        if len(out) >= limit:
            return
        if isinstance(f, Atom):
            out.setdefault((Atom(f.predicate, tuple(b.get(a, a) for a in f.args)), want))
        elif isinstance(f, Not):
            walk(f.child, b, not want)
        elif isinstance(f, (And, Or)):
            for c in f.children:
                walk(c, b, want)
        elif isinstance(f, Imply):
            walk(f.antecedent, b, not want)
            walk(f.consequent, b, want)
        elif isinstance(f, Quantifier):
            bindings: list[dict[str, str]] = [dict(b)]
            for var, cat in f.variables:
                bindings = [{**x, var: inst} for x in bindings for inst in by_category.get(cat, [])]
            for x in bindings:
                walk(f.body, x, want)

    walk(goal, {}, True)
    return list(out)


#: Bound on the assignments :func:`goal_holds_renamed` tries (a goal whose interchangeable
#: instances are coupled by one literal, ``nextto seat_1 seat_2``, needs a search).
MAX_RENAMINGS = 20000


def _constants(f: Formula, names: frozenset[str]) -> set[str]:
    """The instance constants of ``names`` that ``f`` mentions."""
    from gala_core.data.bddl import atoms

    return {a for atom in atoms(f) for a in atom.args if a in names}


def goal_holds_renamed(goal: Formula, objects: Mapping[str, str], holds: Holds,
                       classes: list[tuple[str, ...]], budget: int = MAX_RENAMINGS) -> bool:
    """True when ``goal`` holds after renaming interchangeable instances.

    ``classes``: disjoint groups of instances a plan cannot be asked to tell apart (same
    category, same initial states: ``gala_core.evaluation.intended.interchangeable``). The goal
    holds when some one-to-one renaming inside each group makes it true (``(touching seat_1
    bed_1) (nextto seat_2 window_1)`` holds for a plan that put seat 2 by the bed and seat 1 by
    the window). Each constant's candidates are found first (the conjuncts that name it alone),
    then a matching of constants to instances is searched, conjuncts that couple constants
    checked as they are assigned; at most ``budget`` assignments are tried (then: False).
    """
    ev = GoalEvaluator(objects, holds)
    if ev.evaluate(goal):
        return True
    group_of = {x: k for k, group in enumerate(classes) if len(group) > 1 for x in group}
    names = frozenset(group_of)
    parts = [(p, _constants(p, names)) for p in conjuncts(goal)]
    if not names or any(not consts and not ev.evaluate(p) for p, consts in parts):
        return False
    named = sorted({c for _, consts in parts for c in consts})
    domains: dict[str, list[str]] = {}
    for c in named:
        alone = [p for p, consts in parts if consts == {c}]
        domains[c] = [x for x in classes[group_of[c]]
                      if all(ev.evaluate(_substitute(p, {c: x})) for p in alone)]
    coupled = [(p, consts) for p, consts in parts if len(consts) > 1]
    order = sorted(named, key=lambda c: (len(domains[c]), c))
    tries = [0]

    def extend(i: int, binding: dict[str, str], used: set[str]) -> bool:
        if i == len(order):
            return True
        c = order[i]
        for x in domains[c]:
            tries[0] += 1
            if x in used or tries[0] > budget:
                continue
            binding[c] = x
            ok = all(ev.evaluate(_substitute(p, binding)) for p, consts in coupled
                     if c in consts and consts <= binding.keys())
            if ok and extend(i + 1, binding, used | {x}):
                return True
            del binding[c]
        return False

    return extend(0, {}, set())
