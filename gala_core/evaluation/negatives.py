"""Synthetic negatives for the Corr judge: gold plans broken the ways an unfinished plan is.

ActPlan-1K's own classifier adds shuffled sentences as negatives; here the gold plans of the
fit split are broken in ways a planner's plan goes wrong, each a plan no person would accept:

- ``cut_short``: the first half of the steps (the plan stops before it is done);
- ``no_placing``: every placing step removed (nothing is put where the goal wants it);
- ``broken_order``: each placing step swapped with the first earlier step that names the same
  object (the thing is placed before it is fetched);
- ``swapped_objects``: the objects the placing steps move replaced by other objects of the
  same scene that the goal does not name;
- ``other_activity``: the gold plan of another activity (the right scene, the wrong task);
- ``repeat_first_half``: the first half of the steps twice (busy, but never finishes);
- ``drop_last_third``: the plan without its last third (stops two thirds of the way);
- ``no_opening``: every opening step removed (things taken out of, or put into, a closed
  container).

Every rule is generic (plan text and BDDL structure only; no activity, scene or object name),
and every choice is made by a :class:`random.Random` seeded from ``seed`` and the sample id,
so the same samples give the same negatives in any run.
"""

from __future__ import annotations

import random
import re
from collections.abc import Sequence

from gala_core.data.plans import parse_step

#: Canonical verbs that put a thing somewhere (the steps ``no_placing`` removes).
PLACING_VERBS = frozenset({"place_inside", "place_on_top", "place_next_to", "place_under",
                           "place_on_floor"})
KINDS = ("cut_short", "no_placing", "broken_order", "swapped_objects", "other_activity",
         "repeat_first_half", "drop_last_third", "no_opening")


def _rng(seed: int, sample_id: str, kind: str) -> random.Random:
    return random.Random(f"{seed}:{sample_id}:{kind}")


def cut_short(steps: Sequence[str]) -> list[str]:
    """The first half of the steps (rounded down)."""
    return list(steps[: len(steps) // 2])


def repeat_first_half(steps: Sequence[str]) -> list[str]:
    """The first half of the steps (rounded down), twice."""
    return list(steps[: len(steps) // 2]) * 2


def drop_last_third(steps: Sequence[str]) -> list[str]:
    """The steps without the last third (rounded down)."""
    return list(steps[: len(steps) - len(steps) // 3])


def no_placing(steps: Sequence[str]) -> list[str]:
    """The plan with every placing step (:data:`PLACING_VERBS`) removed."""
    return [s for s in steps if parse_step(s).verb not in PLACING_VERBS]


def no_opening(steps: Sequence[str]) -> list[str]:
    """The plan with every opening step (canonical verb ``open``) removed."""
    return [s for s in steps if parse_step(s).verb != "open"]


def _moved(step: str) -> str:
    """The object a step acts on: a placing step's last argument (``place_inside(box, cup)``
    moves the cup), any other step's first."""
    parsed = parse_step(step)
    if not parsed.args:
        return ""
    return (parsed.args[-1] if parsed.verb in PLACING_VERBS else parsed.args[0]).strip().lower()


def broken_order(steps: Sequence[str]) -> list[str]:
    """Each placing step swapped with the first earlier step naming its object (so the thing
    is placed before it is fetched); a plan with no such pair comes back reversed."""
    out = list(steps)
    swapped = False
    for i, step in enumerate(list(out)):
        if parse_step(step).verb not in PLACING_VERBS:
            continue
        obj = _moved(step)
        if not obj:
            continue
        for j in range(i):
            if _moved(out[j]) == obj and parse_step(out[j]).verb not in PLACING_VERBS:
                out[i], out[j] = out[j], out[i]
                swapped = True
                break
    return out if swapped else list(reversed(steps))


def _replace_word(step: str, old: str, new: str) -> str:
    # whole-token replacement inside the argument list only (the verb stays)
    head, sep, tail = step.partition("(")
    if not sep:
        return step
    return head + sep + re.sub(rf"(?<![\w.]){re.escape(old)}(?![\w.])", new, tail,
                               flags=re.IGNORECASE)


def swapped_objects(steps: Sequence[str], goal_objects: set[str], scene_objects: Sequence[str],
                    rng: random.Random) -> list[str] | None:
    """The objects that placing steps move, each replaced (in every step naming it) by another
    scene object the goal does not name. None when nothing can be swapped.

    Args:
        steps: the gold plan's steps.
        goal_objects: lower-cased object names (instances and categories) the goal names.
        scene_objects: the instances of the scene (BDDL ``:objects``), in a stable order.
        rng: the seeded choice of replacements.
    """
    moved = sorted({_moved(s) for s in steps if parse_step(s).verb in PLACING_VERBS} - {""})
    pool = [o for o in scene_objects if o.lower() not in goal_objects
            and o.lower() not in moved and not o.lower().startswith(("floor", "agent"))]
    if not moved or not pool:
        return None
    mapping = {m: rng.choice(pool) for m in moved}
    out = []
    for s in steps:
        for old, new in mapping.items():
            s = _replace_word(s, old, new)
        out.append(s)
    return out if out != list(steps) else None


#: The kinds made from the plan alone.
_PLAN_ONLY = {"cut_short": cut_short, "no_placing": no_placing, "broken_order": broken_order,
              "repeat_first_half": repeat_first_half, "drop_last_third": drop_last_third,
              "no_opening": no_opening}


def make_negatives(samples: Sequence[dict], plan_col: str = "gold_2", *, seed: int = 0,
                   kinds: Sequence[str] = KINDS) -> list[dict]:
    """Negatives made from ``samples``' ``plan_col`` gold plans.

    Args:
        samples: SAMPLES rows (``sample_id``, ``activity``, ``bddl`` / ``bddl_ok``, the plan
            column); only these are read (pass the fit split alone).
        plan_col: the gold style the negatives are made from (``gold_1`` or ``gold_2``).
        seed: the seed of every random choice (default 0).
        kinds: which of :data:`KINDS` to make.

    Returns:
        one dict per negative: ``sample_id``, ``activity``, ``kind``, ``plan`` (list of
        steps) and ``base`` (``plan_col``). Empty or unchanged plans are left out.
    """
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown:
        raise ValueError(f"unknown negative kinds {unknown}; known: {list(KINDS)}")
    from gala_core.data.bddl import BddlError, parse_problem
    from gala_core.evaluation.goals import goal_literals

    ordered = sorted(samples, key=lambda s: s["sample_id"])
    by_activity: dict[str, list[dict]] = {}
    for s in ordered:
        if s.get(plan_col):
            by_activity.setdefault(s["activity"], []).append(s)
    activities = sorted(by_activity)
    out: list[dict] = []
    for s in ordered:
        steps = list(s.get(plan_col) or [])
        if not steps:
            continue
        made: dict[str, list[str] | None] = {
            kind: fn(steps) for kind, fn in _PLAN_ONLY.items() if kind in kinds}
        if "swapped_objects" in kinds and s.get("bddl_ok"):
            try:
                problem = parse_problem(s["bddl"], source=s.get("bddl_path") or s["sample_id"])
            except BddlError:
                problem = None
            if problem is not None:
                named = {a.lower() for atom, _ in goal_literals(problem.goal, problem.objects)
                         for a in atom.args}
                named |= {problem.objects.get(a, a).lower() for a in named}
                made["swapped_objects"] = swapped_objects(
                    steps, named, sorted(problem.objects),
                    _rng(seed, s["sample_id"], "swapped_objects"))
        if "other_activity" in kinds:
            others = [a for a in activities if a != s["activity"]]
            if others:
                rng = _rng(seed, s["sample_id"], "other_activity")
                made["other_activity"] = list(rng.choice(by_activity[rng.choice(others)])
                                              [plan_col])
        for kind in KINDS:
            plan = made.get(kind)
            if plan and plan != steps:
                out.append({"sample_id": s["sample_id"], "activity": s["activity"],
                            "kind": kind, "plan": plan, "base": plan_col})
    return out
