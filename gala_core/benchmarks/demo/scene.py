"""Procedural households and the BDDL problems built in them.

A household is a set of rooms with furniture (each furniture piece ``inroom`` its room); an
activity template adds the task's objects to a :class:`ProblemBuilder` (``ontop`` / ``inside``
furniture or ``onfloor``, with states such as ``stained`` or ``frozen``), a few distractor
objects make the scene less tidy than the task, and :meth:`ProblemBuilder.to_bddl` writes the
BEHAVIOR-style problem that :mod:`gala_core.data.bddl` parses.

Vocabulary: WordNet-style synsets as BEHAVIOR uses them. Lemmas are unique per category and
avoid the words the grounder reads as states or relations (``dry``, ``on``, ``with``), so that
the plan argument ``electric_refrigerator_1`` names exactly ``electric_refrigerator.n.01_1``.
Everything is drawn from a ``random.Random`` the caller seeds: same seed, same household.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from gala_core.data.bddl import category_label, instance_category

#: room -> furniture that may stand in it (synsets). Openable ones get an explicit open fact.
ROOM_FURNITURE: dict[str, tuple[str, ...]] = {
    "kitchen": ("countertop.n.01", "electric_refrigerator.n.01", "cabinet.n.01", "sink.n.01",
                "stove.n.01", "dishwasher.n.01", "ashcan.n.01"),
    "dining_room": ("table.n.02", "chair.n.01", "sideboard.n.01"),
    "living_room": ("sofa.n.01", "coffee_table.n.01", "shelf.n.01", "television_receiver.n.01"),
    "bathroom": ("sink.n.01", "bathtub.n.01", "toilet.n.02", "cabinet.n.01"),
    "bedroom": ("bed.n.01", "dresser.n.01", "shelf.n.01"),
    "utility_room": ("washer.n.03", "clothes_dryer.n.01", "shelf.n.01", "hamper.n.02"),
}
OPENABLE_FURNITURE = frozenset({"electric_refrigerator.n.01", "cabinet.n.01", "dishwasher.n.01",
                                "dresser.n.01", "washer.n.03", "clothes_dryer.n.01",
                                "hamper.n.02", "sideboard.n.01"})
#: surfaces small things can stand on (distractors and template items)
SURFACES = frozenset({"countertop.n.01", "table.n.02", "coffee_table.n.01", "shelf.n.01",
                      "sideboard.n.01", "bed.n.01", "sofa.n.01", "chair.n.01", "dresser.n.01"})
#: small objects that may lie around as distractors (never one a template uses)
DISTRACTORS = ("pen.n.01", "magazine.n.01", "remote_control.n.01", "vase.n.01",
               "pillow.n.01", "notebook.n.01", "lamp.n.02", "picture_frame.n.01",
               "houseplant.n.01", "jar.n.01", "clock.n.01", "umbrella.n.01")
DISTRACTOR_STATES = ("dusty", "stained", None, None, None)
ROOMS = tuple(ROOM_FURNITURE)


@dataclass
class Household:
    """Rooms and their furniture categories (an instance name is assigned per problem)."""

    name: str
    rooms: dict[str, list[str]]

    @classmethod
    def build(cls, name: str, rng: random.Random, required: dict[str, set[str]]) -> "Household":
        """Rooms of ``required`` (room -> furniture that must be there) plus 1-2 more, each
        with its required furniture and 1-2 random extra pieces."""
        extra_rooms = [r for r in ROOMS if r not in required]
        chosen = set(required) | set(rng.sample(extra_rooms, k=min(len(extra_rooms),
                                                                    rng.randint(1, 2))))
        rooms: dict[str, list[str]] = {}
        for room in ROOMS:  # fixed order: the household does not depend on set order
            if room not in chosen:
                continue
            must = [c for c in ROOM_FURNITURE[room] if c in required.get(room, set())]
            others = [c for c in ROOM_FURNITURE[room] if c not in must]
            rooms[room] = must + rng.sample(others, k=min(len(others), rng.randint(1, 2)))
        return cls(name, rooms)


@dataclass
class ProblemBuilder:
    """Objects and ``:init`` facts of one problem, in insertion order."""

    name: str
    objects: dict[str, str] = field(default_factory=dict)  # instance -> category
    facts: list[tuple[bool, str, tuple[str, ...]]] = field(default_factory=list)
    furniture: dict[tuple[str, str], str] = field(default_factory=dict)  # (room, cat) -> inst
    floors: dict[str, str] = field(default_factory=dict)  # room -> floor instance

    def new(self, category: str) -> str:
        k = 1 + sum(1 for c in self.objects.values() if c == category)
        inst = f"{category}_{k}"
        self.objects[inst] = category
        return inst

    def fact(self, predicate: str, *args: str, positive: bool = True) -> None:
        self.facts.append((positive, predicate, tuple(args)))

    def floor(self, room: str) -> str:
        if room not in self.floors:
            self.floors[room] = self.new("floor.n.01")
            self.fact("inroom", self.floors[room], room)
        return self.floors[room]

    def piece(self, room: str, category: str, *, open_: bool | None = None) -> str:
        """The furniture ``category`` of ``room`` (created with its ``inroom`` fact)."""
        key = (room, category)
        if key not in self.furniture:
            inst = self.new(category)
            self.furniture[key] = inst
            self.fact("inroom", inst, room)
            self.floor(room)
            if category in OPENABLE_FURNITURE:
                self.fact("open", inst, positive=bool(open_))
        elif open_ is not None and category in OPENABLE_FURNITURE:
            inst = self.furniture[key]
            self.facts = [f for f in self.facts if f[1:] != ("open", (inst,))]
            self.fact("open", inst, positive=open_)
        return self.furniture[key]

    def item(self, category: str, relation: str, support: str, *states: str) -> str:
        inst = self.new(category)
        self.fact(relation, inst, support)
        for state in states:
            self.fact(state, inst)
        return inst

    def is_open(self, inst: str) -> bool:
        return (True, "open", (inst,)) in self.facts

    def add_household(self, house: Household, rooms: list[str]) -> None:
        """The household's furniture in ``rooms`` (closed unless a template opened it)."""
        for room in rooms:
            for category in house.rooms.get(room, []):
                self.piece(room, category)

    def add_distractors(self, rng: random.Random, used: set[str], k: int) -> None:
        """``k`` small objects on random surfaces, of categories no template object has."""
        surfaces = [inst for (_, cat), inst in sorted(self.furniture.items()) if cat in SURFACES]
        pool = [c for c in DISTRACTORS if c not in used]
        if not surfaces or not pool:
            return
        for category in rng.sample(pool, k=min(k, len(pool))):
            state = rng.choice(DISTRACTOR_STATES)
            self.item(category, "ontop", rng.choice(surfaces), *([state] if state else []))

    def place_agent(self, rng: random.Random) -> None:
        agent = self.new("agent.n.01")
        self.fact("onfloor", agent, self.floors[rng.choice(sorted(self.floors))])

    def to_bddl(self, goal: str) -> str:
        """The BDDL problem text: objects grouped by category, facts in order, the goal."""
        by_cat: dict[str, list[str]] = {}
        for inst, cat in self.objects.items():
            by_cat.setdefault(cat, []).append(inst)
        order = sorted(by_cat, key=lambda c: (c in ("floor.n.01", "agent.n.01"), c == "agent.n.01"))
        lines = [f"(define (problem {self.name})", "    (:domain igibson)", "    (:objects"]
        lines += [f"        {' '.join(by_cat[c])} - {c}" for c in order]
        lines += ["    )", "    (:init"]
        for positive, pred, args in self.facts:
            atom = f"({pred} {' '.join(args)})"
            lines.append(f"        {atom if positive else f'(not {atom})'}")
        lines += ["    )", "    (:goal", f"        {goal}", "    )", ")", ""]
        return "\n".join(lines)


def ref(inst: str) -> str:
    """Plan argument of an instance, ActPlan-1K style: ``electric_refrigerator.n.01_1`` ->
    ``electric_refrigerator_1``."""
    cat, k = inst.rsplit("_", 1)
    return f"{cat.split('.n.')[0]}_{k}"


def compact_ref(inst: str) -> str:
    """The second annotation style: ``electric_refrigerator1``."""
    cat, k = inst.rsplit("_", 1)
    return f"{cat.split('.n.')[0]}{k}"


def label(inst_or_cat: str) -> str:
    """Readable name for task text: ``electric_refrigerator.n.01_1`` -> ``electric refrigerator``."""
    return category_label(instance_category(inst_or_cat) or inst_or_cat)


def var(category: str) -> str:
    return f"?{category}"


def g(inst: str) -> str:
    """A ground instance as a goal term."""
    return f"?{inst}"
