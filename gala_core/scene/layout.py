"""A deterministic 2-D layout of a BDDL scene graph, for instances shipped without images.

Positions only need to reproduce what a camera would show about *proximity*: objects on or in
the same piece of furniture are close, furniture of one room is nearer each other than to other
rooms' furniture. Construction:

1. rooms (from ``inroom``), sorted by name, are laid along the x axis, each room's box wide
   enough for its furniture plus ``room_gap`` between rooms;
2. furniture (objects placed by ``inroom``) sits on a grid inside its room, ``furniture_spacing``
   apart;
   (floors take a cell too, so objects on the floor form their own group);
3. every other object is placed on a circle of radius ``object_radius`` around its anchor (the
   object it is ``ontop``/``inside``/``under``/``nextto``; a floor means the room's centre),
   siblings spread evenly by name order; nesting halves the radius each level.
Objects with no anchor at all go to a virtual room ``unplaced``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gala_core.data.bddl import NON_OBJECT_CATEGORIES, BddlProblem

ANCHOR_RELATIONS = ("inside", "ontop", "under", "onfloor", "nextto", "touching")


@dataclass(frozen=True, kw_only=True)
class LayoutParams:
    room_gap: float
    furniture_spacing: float
    object_radius: float

    @classmethod
    def from_dict(cls, cfg: dict) -> "LayoutParams":
        from gala_core.config import params_from

        return params_from(cls, cfg, "detect.layout")


def anchors(problem: BddlProblem) -> dict[str, str]:
    """object -> the object it rests on/in/next to (first relation by priority, then order)."""
    found: dict[str, tuple[int, str]] = {}
    for lit in problem.init:
        atom = lit.atom
        if not lit.positive or atom.predicate not in ANCHOR_RELATIONS or len(atom.args) != 2:
            continue
        obj, other = atom.args
        if obj == other:
            continue
        rank = ANCHOR_RELATIONS.index(atom.predicate)
        if obj not in found or rank < found[obj][0]:
            found[obj] = (rank, other)
    return {obj: other for obj, (_, other) in found.items()}


def layout(problem: BddlProblem, params: LayoutParams) -> dict[str, tuple[float, float]]:
    """Position of every declared instance except the agent (floors included, as anchors)."""
    rooms_of = problem.rooms
    anchor_of = anchors(problem)
    names = [n for n, c in problem.objects.items() if c != "agent.n.01"]

    # Furniture: objects with a room and no anchor object of their own (floors included).
    furniture_by_room: dict[str, list[str]] = {}
    for name in names:
        if name in rooms_of and (name not in anchor_of or
                                 problem.objects.get(anchor_of[name]) in NON_OBJECT_CATEGORIES):
            furniture_by_room.setdefault(rooms_of[name], []).append(name)

    pos: dict[str, tuple[float, float]] = {}
    room_centre: dict[str, tuple[float, float]] = {}
    x0 = 0.0
    for room in sorted(furniture_by_room) + ["unplaced"]:
        # Floors take a grid cell like furniture, so things on the floor form their own group.
        members = sorted(furniture_by_room.get(room, []))
        cols = max(1, math.ceil(math.sqrt(len(members))))
        rows = max(1, math.ceil(len(members) / cols))
        width = (cols - 1) * params.furniture_spacing
        height = (rows - 1) * params.furniture_spacing
        centre = (x0 + width / 2, height / 2)
        room_centre[room] = centre
        for k, name in enumerate(members):
            pos[name] = (x0 + (k % cols) * params.furniture_spacing,
                         (k // cols) * params.furniture_spacing)
        x0 += width + params.room_gap

    furniture = set(pos)

    def depth(obj: str, seen: frozenset = frozenset()) -> int:
        """0 when ``obj`` rests on furniture or a room, +1 per level of nesting."""
        target = anchor_of.get(obj)
        if target is None or target in furniture or target in seen or target not in problem.objects:
            return 0
        return depth(target, seen | {obj}) + 1

    siblings: dict[str, list[str]] = {}
    for name in sorted(names):
        if name not in pos:
            siblings.setdefault(anchor_of.get(name, f"room:{rooms_of.get(name, 'unplaced')}"),
                                []).append(name)

    def place(obj: str, seen: frozenset = frozenset()) -> tuple[float, float]:
        if obj in pos:
            return pos[obj]
        target = anchor_of.get(obj)
        key = target if target in problem.objects and target not in seen else None
        if key is None:
            key = f"room:{rooms_of.get(obj, 'unplaced')}"
            centre = room_centre.get(rooms_of.get(obj, "unplaced"), room_centre["unplaced"])
        else:
            centre = place(key, seen | {obj})
        group = siblings.get(anchor_of.get(obj, f"room:{rooms_of.get(obj, 'unplaced')}"), [obj])
        k = group.index(obj) if obj in group else 0
        radius = params.object_radius / (2 ** depth(obj))
        angle = 2 * math.pi * k / max(1, len(group))
        pos[obj] = (centre[0] + radius * math.cos(angle), centre[1] + radius * math.sin(angle))
        return pos[obj]

    for name in sorted(names):
        place(name)
    return {name: (round(pos[name][0], 9), round(pos[name][1], 9)) for name in names}
