"""Reference rooms: where BDDL says each object is, for the checks of area labels and probes.

An object's room is its own ``inroom`` atom, else the room of what it rests on / in / next to
(the anchor chain of :func:`gala_core.scene.layout.anchors`), followed until a room is found.
A hyperedge's reference room is the majority room of its members (ties: the room name that
sorts first), ``None`` when no member has one. This reads the BDDL ``:init`` only; it is ground
truth for metrics, never an input of a labeller or an encoder.
"""

from __future__ import annotations

import collections
from collections.abc import Iterable

from gala_core.data.bddl import BddlProblem
from gala_core.scene.layout import anchors


def object_rooms(problem: BddlProblem) -> dict[str, str | None]:
    """instance -> its reference room (``None`` when no chain reaches an ``inroom``)."""
    direct = problem.rooms
    anchor_of = anchors(problem)
    out: dict[str, str | None] = {}
    for name in problem.objects:
        room, current, seen = None, name, set()
        while current is not None and current not in seen:
            if current in direct:
                room = direct[current]
                break
            seen.add(current)
            current = anchor_of.get(current)
        out[name] = room
    return out


def majority_room(rooms: Iterable[str | None]) -> str | None:
    """The most common non-null room (ties: alphabetical first), ``None`` when there is none."""
    counts = collections.Counter(r for r in rooms if r)
    if not counts:
        return None
    best = max(counts.values())
    return min(r for r, c in counts.items() if c == best)
