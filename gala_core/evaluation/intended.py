"""The ``intended`` reading of a plan: what its writer meant, by generic rules only.

``evaluate.simulator.reading: intended`` adds these rules to the faithful reading
(``docs/simulator.md``, "The intended reading", gives each one with its test). Nothing here
knows about a particular activity, scene or object: the rules read the plan's text, the BDDL
problem's own facts and the category lemmas.

- **names** (:func:`state_filter`, :func:`split_compound`, :func:`room_alias`): a name that
  tells an instance apart (``book_on_shelf_1``, ``dusty_shoe_2``, ``sock_sofa``,
  ``dining_table``) picks it out the way a person reads it; the same name keeps meaning the
  same instance for the rest of the plan (``WorldState.bound_names``);
- **argument roles** (:func:`receptacles`): of two objects in hand, the one the problem uses as
  a container or surface is the target of a placing step; of a tool verb's arguments, the
  cleaning / cutting tool is the tool;
- **interchangeable instances** (:func:`interchangeable`): instances of one category that
  start alike and that the goal names one by one may be swapped when the goal is checked
  (``gala_core.evaluation.goals.goal_holds_renamed``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from gala_core.data.bddl import BddlProblem, atoms

#: State words of a name (``dusty_shoe_1``) -> the unary fact they describe at ``:init``.
STATE_FACTS = {"dusty": "dusty", "stained": "stained", "dirty": "stained", "sliced": "sliced",
               "frozen": "frozen", "soaked": "soaked", "wet": "soaked", "cooked": "cooked",
               "burnt": "burnt", "burned": "burnt"}
#: The longest name :func:`state_filter` looks at (names are bounded before any regex).
MAX_NAME_CHARS = 120
_WORD_RE = re.compile(r"[a-z]+")


def state_filter(raw: str, problem: BddlProblem) -> tuple[str, ...]:
    """The initial-state facts a name's state words ask for: ``dusty_shoe_1`` -> ("dusty",).

    Only facts some instance of the problem has at ``:init`` count (a state word that fits no
    instance describes nothing the plan could tell apart)."""
    words = _WORD_RE.findall(str(raw)[:MAX_NAME_CHARS].lower())
    wanted = tuple(dict.fromkeys(STATE_FACTS[w] for w in words if w in STATE_FACTS))
    present = {lit.atom.predicate for lit in problem.init
               if lit.positive and len(lit.atom.args) == 1}
    return tuple(p for p in wanted if p in present)


def init_unary(problem: BddlProblem) -> dict[str, frozenset[tuple[bool, str]]]:
    """instance -> its unary literals at ``:init`` ((positive, predicate) pairs)."""
    out: dict[str, set[tuple[bool, str]]] = {o: set() for o in problem.objects}
    for lit in problem.init:
        if len(lit.atom.args) == 1 and lit.atom.args[0] in out:
            out[lit.atom.args[0]].add((lit.positive, lit.atom.predicate))
    return {o: frozenset(v) for o, v in out.items()}


def interchangeable(problem: BddlProblem) -> list[tuple[str, ...]]:
    """Groups of instances the goal may not tell apart: movable instances (no ``inroom``) of
    one category, named one by one in the goal, with the same unary facts at ``:init``.

    ``(not (stained plate_1))`` never lets a clean plate stand in for the stained one (their
    initial states differ); a piece of furniture is never swapped (a place the task names).
    """
    named = {a for atom in atoms(problem.goal) for a in atom.args if a in problem.objects}
    unary = init_unary(problem)
    groups: dict[tuple, list[str]] = {}
    for inst in sorted(named):
        cat = problem.objects[inst]
        if inst in problem.rooms or cat in ("agent.n.01", "floor.n.01"):
            continue
        groups.setdefault((cat, unary[inst]), []).append(inst)
    return [tuple(g) for _, g in sorted(groups.items()) if len(g) > 1]


def receptacles(problem: BddlProblem) -> frozenset[str]:
    """Instances the problem uses as a container or surface: the second argument of an
    ``inside`` / ``ontop`` / ``under`` literal of ``:init`` or ``:goal``."""
    rels = ("inside", "ontop", "under")
    found = {a.args[1] for a in _placement_atoms(problem) if a.predicate in rels}
    return frozenset(x for x in found if x in problem.objects)


def _placement_atoms(problem: BddlProblem) -> list:
    """The binary atoms of ``:init`` and of the goal's ground literals (quantifiers expanded)."""
    from gala_core.evaluation.goals import goal_literals

    found = [lit.atom for lit in problem.init]
    found += [atom for atom, _ in goal_literals(problem.goal, problem.objects)]
    return [a for a in found if len(a.args) == 2]


def surface_or_container(problem: BddlProblem) -> dict[str, str]:
    """category -> "ontop" / "inside" for the categories the problem uses only as a surface or
    only as a container (second argument of ``ontop`` / ``inside`` in ``:init`` and ``:goal``):
    a plate is put things *on*, a basket things *in*, whatever verb the plan writes."""
    uses: dict[str, set[str]] = {}
    for atom in _placement_atoms(problem):
        if atom.predicate in ("ontop", "inside"):
            cat = problem.objects.get(atom.args[1])
            if cat is not None:
                uses.setdefault(cat, set()).add(atom.predicate)
    return {cat: next(iter(u)) for cat, u in uses.items() if len(u) == 1}


_LETTER_RE = re.compile(r"^(?P<base>[a-z][a-z_]*?)_(?P<letter>[a-j])$")


def letter_index(text: str) -> str | None:
    """``carton_a`` -> ``carton_1``: a trailing letter numbers instances like a digit."""
    m = _LETTER_RE.match(text[:MAX_NAME_CHARS])
    return f"{m.group('base')}_{ord(m.group('letter')) - ord('a') + 1}" if m else None


def room_alias(text: str, rooms: Iterable[str]) -> tuple[str | None, str]:
    """``dining_table`` -> ("dining_room", "table"): a name that starts with the first word of
    a ``<word>_room`` room (the dining table is the table of the dining room), or ends with a
    room written in one word (``pop1_livingroom``)."""
    for room in sorted(rooms, key=len, reverse=True):
        if room.endswith("_room") and "_" not in room[: -len("_room")]:
            word = room[: -len("_room")]
            if text.startswith(word + "_") and not text.startswith(room + "_"):
                return room, text[len(word) + 1:]
        compact = room.replace("_", "")
        if compact != room and text.endswith("_" + compact):  # pop1_livingroom
            return room, text[: -len(compact) - 1]
    return None, text


def split_compound(text: str) -> list[tuple[str, str]]:
    """Every split of ``sock_sofa`` / ``gym_shoe_floor`` into (head, place) word runs, the
    longest head first: a thing named by where it is, without a relation word."""
    words = text.split("_")
    return [("_".join(words[:i]), "_".join(words[i:])) for i in range(len(words) - 1, 0, -1)]
