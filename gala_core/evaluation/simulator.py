"""A symbolic household simulator on the BDDL ``:init`` state.

The state (:class:`WorldState`) holds the agent's location (an instance or a room), the objects
in hand (``hand_capacity`` of them at most, ``None`` = unbounded), binary relations
(``ontop``, ``inside``, ``onfloor``, ``under``, ``nextto``, ``touching``) and unary states
(``open``, ``toggled_on``, ``stained``, ``dusty``, ``soaked``, ``sliced``, ``cooked``, ``frozen``,
``burnt``, ...). Plans are executed step by step with the preconditions and effects of
:data:`RULES`, the one rule table (documented in ``docs/simulator.md``). A step that cannot
execute leaves the state unchanged and its trace entry says why.

Generic physics only: nothing here knows about a particular activity or instance. Object
affordances come from the category lemma (keyword lists below) and from the problem's own
facts (an object with an ``open`` fact is openable; one with ``inroom`` is a fixture).

Derived predicates used by goal evaluation (:meth:`WorldState.holds`):
``inside`` is transitive (the apple in the bowl in the fridge is inside the fridge);
``nextto(a, b)`` holds for an explicit ``nextto`` fact in either order, for two objects that
rest on / in the same support, and reflexively (the BDDL repair of ``?x_1`` inside a
quantifier over ``?x`` yields ``nextto(x, x)``); ``touching(a, b)`` holds for ``ontop`` either way, ``nextto`` or
an explicit fact; ``onfloor(a, f)`` holds for an object resting on floor ``f``.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from gala_core.data import taxonomy
from gala_core.data.bddl import Atom, BddlProblem
from gala_core.data.plans import Step, parse_plan
from gala_core.evaluation.goals import goal_holds, goal_holds_renamed, unsatisfied_conjuncts
from gala_core.evaluation.grounding import Grounder, Grounding, normalise_text
from gala_core.evaluation.intended import interchangeable, receptacles, surface_or_container

PLACEMENT = ("ontop", "inside", "onfloor", "under")
SYMMETRIC = ("nextto", "touching")

# Affordances come from the bddl package's taxonomy (gala_core/data/taxonomy.py) for every
# synset it covers (213 of ActPlan-1K's 218). These lemma words (last word of the category
# lemma, or any word for compound lemmas) are read only for a synset it does not cover, and for
# the two affordances it has no ability for (WASHER_WORDS, VESSEL_WORDS).
OPENABLE_WORDS = frozenset({
    "cabinet", "refrigerator", "fridge", "freezer", "drawer", "oven", "microwave", "dishwasher",
    "door", "window", "washer", "dryer", "closet", "wardrobe", "locker", "mailbox", "dresser",
    "trunk", "chest", "jar", "bottle", "toilet", "car", "package", "carton", "box", "suitcase",
    "backpack", "bag", "briefcase", "lid", "container", "case", "envelope", "present", "gift",
})
TOGGLEABLE_WORDS = frozenset({
    "stove", "oven", "microwave", "sink", "faucet", "tap", "light", "lamp", "television", "tv",
    "computer", "dishwasher", "washer", "dryer", "refrigerator", "toaster", "kettle",
    "coffee_maker", "maker", "printer", "fan", "radio", "blender", "heater", "scanner", "modem",
    "facsimile", "fax", "alarm", "shower", "bathtub", "tub", "hose", "vacuum", "iron", "router",
    "candle", "fireplace", "grill", "cooktop", "burner", "hairdryer", "machine", "speaker",
})
HEAT_WORDS = frozenset({"stove", "oven", "microwave", "toaster", "grill", "cooktop", "burner",
                        "fireplace", "kettle"})
WATER_WORDS = frozenset({"sink", "faucet", "tap", "shower", "bathtub", "tub", "hose", "pool"})
WASHER_WORDS = frozenset({"dishwasher", "washer", "washing_machine"})
VESSEL_WORDS = frozenset({"teapot", "kettle", "pot", "saucepan", "pan", "bucket", "bowl",
                          "cup", "mug", "basin", "jar", "bottle", "teacup", "pitcher"})
SLICER_WORDS = frozenset({"knife", "cleaver", "scissors", "slicer", "blade", "saw", "peeler"})
CLEANER_WORDS = frozenset({"rag", "towel", "dishtowel", "cloth", "sponge", "brush", "scrubber",
                           "broom", "mop", "duster", "vacuum", "wipe", "detergent", "soap",
                           "cleaner", "cleanser", "polish", "paper_towel", "piece_of_cloth",
                           "toothbrush", "scraper", "squeegee"})


@dataclass(frozen=True)
class Rule:
    """One row of the rule table.

    ``kind`` selects the effect (its function in :data:`EFFECTS`); ``pre`` lists precondition
    checks (names of :data:`CHECKS`), checked in order, the first failing one is the step's
    reason;
    ``effect`` documents the effect; ``param`` is a kind-specific parameter (a relation for
    ``place``, a state for ``set``/``unset``, ...).
    """

    kind: str
    pre: tuple[str, ...]
    effect: str
    param: str | None = None


_REACH = ("obj_grounded", "obj_reachable")
_TOOL = ("obj_grounded", "obj_reachable", "tool_reachable")
_PLACE = ("obj_grounded", "obj_held", "target_grounded", "target_reachable", "target_not_obj")

#: THE rule table: canonical verb (``gala_core.data.plans.VERB_TABLE``) -> rule.
RULES: dict[str, Rule] = {
    "walk_to": Rule("navigate", (),
                    "agent_at := X; agent_room := room(X); 'under_X' / 'near_X' / 'next_to_X' "
                    "also remember that relation for the next placement on the floor; an "
                    "unknown place (not in the BDDL) keeps the agent in its room"),
    "grab": Rule("grab", ("obj_grounded", "obj_movable", "obj_reachable",
                          "obj_not_in_closed", "hand_free"),
                 "X leaves its support (its contents travel with it); X in hand"),
    "place_inside": Rule("place", _PLACE + ("target_open",),
                         "inside(X, T); hand freed; X placed", "inside"),
    "place_on_top": Rule("place", _PLACE, "ontop(X, T) (onfloor if T is a floor)", "ontop"),
    "place_next_to": Rule("place", _PLACE, "nextto(X, T), X rests where T rests", "nextto"),
    "place_under": Rule("place", _PLACE, "under(X, T)", "under"),
    "place_on_floor": Rule("place_floor", ("obj_grounded", "obj_held"),
                           "onfloor(X, floor of the agent's room)", "onfloor"),
    "open": Rule("set", ("scene_obj_grounded", "obj_reachable", "obj_openable"), "open(X)",
                 "open"),
    "close": Rule("unset", ("scene_obj_grounded", "obj_reachable", "obj_openable"),
                  "not open(X)", "open"),
    "switch_on": Rule("toggle_on", ("scene_obj_grounded", "obj_reachable", "obj_toggleable"),
                      "toggled_on(X); heat source: contents cooked (and soaked in a vessel); "
                      "water source: contents soaked, stains rinsed", "toggled_on"),
    "switch_off": Rule("unset", ("scene_obj_grounded", "obj_reachable", "obj_toggleable"),
                       "not toggled_on(X)", "toggled_on"),
    "clean": Rule("clean", _TOOL + ("clean_tool",), "not stained(X), not dusty(X)"),
    "wipe": Rule("clean", _TOOL + ("clean_tool",), "not stained(X), not dusty(X)"),
    "scrub": Rule("clean", _TOOL + ("clean_tool",), "not stained(X), not dusty(X)"),
    "rinse": Rule("clean", _TOOL, "not stained(X), not dusty(X)"),
    "wash": Rule("clean", _TOOL, "not stained(X), not dusty(X)"),
    "brush": Rule("clean", _TOOL + ("clean_tool",), "not stained(X), not dusty(X)"),
    "polish": Rule("clean", _TOOL + ("clean_tool",), "not stained(X), not dusty(X)"),
    "dust": Rule("clean", _TOOL + ("clean_tool",), "not dusty(X)"),
    "mop": Rule("clean", _TOOL + ("clean_tool",), "not stained(X), not dusty(X)"),
    "sweep": Rule("clean", _TOOL + ("clean_tool",), "not stained(X), not dusty(X)"),
    "dry": Rule("unset", _TOOL, "not soaked(X)", "soaked"),
    "slice": Rule("set", _TOOL + ("slice_tool",), "sliced(X)", "sliced"),
    "cook": Rule("set", _REACH, "cooked(X)", "cooked"),
    "soak": Rule("set", _TOOL, "soaked(X)", "soaked"),
    "pour": Rule("pour", ("obj_grounded", "obj_reachable"),
                 "pour X into T: T soaked (a liquid poured on it)"),
    "empty": Rule("empty", ("obj_grounded", "obj_reachable"),
                  "everything inside X moves inside T (or onto X's support)"),
    "freeze": Rule("set", _REACH, "frozen(X)", "frozen"),
    "thaw": Rule("unset", _REACH, "not frozen(X)", "frozen"),
    "fold": Rule("noop", _REACH, "none (state not modelled)"),
    "unfold": Rule("noop", _REACH, "none (state not modelled)"),
    "iron": Rule("noop", _REACH, "none (state not modelled)"),
    "apply": Rule("apply", ("obj_grounded", "obj_reachable"),
                  "apply(X, T) with a cleaning agent/tool X cleans T (as clean)"),
    "wait": Rule("wait", (), "frozen things outside a freezer/fridge thaw"),
    "flush": Rule("noop", _REACH, "none"),
    "stir": Rule("noop", _REACH, "none"),
    "assemble": Rule("noop", _REACH, "none"),
    "disassemble": Rule("noop", _REACH, "none"),
}


READINGS = ("strict", "faithful", "intended")
#: Readings that include the faithful rules (``intended`` adds its own on top).
FAITHFUL_READINGS = ("faithful", "intended")
COLD_WORDS = frozenset({"refrigerator", "fridge", "freezer"})


@dataclass(kw_only=True)
class SimConfig:
    """Simulator parameters (``params.yaml: evaluate``)."""

    hand_capacity: int | None  # objects in hand at once; None = unbounded (measured)
    proximity: str  # "spot": same piece of furniture; "room": same room; "any"
    require_open: bool  # place_inside / grab from inside need the container open
    clean_needs_tool: bool  # wipe/scrub/... need a cleaning tool in reach
    slice_needs_tool: bool  # slice needs a knife-like tool in reach
    grounding_threshold: float
    # Which containers start closed: "openable" = every thing the taxonomy makes openable
    # without an (open X) fact (BDDL's own semantics: an absent fact is false); "explicit" =
    # only those the BDDL :init says are not open (annotators often omit open()).
    closed_default: str
    strict_affordances: bool  # open/close/switch only on objects that afford it
    undeclared_scene_objects: bool  # open(door) / place on an undeclared counter
    implicit_grab: bool  # placing a reachable, movable object that is not held picks it up
    max_steps: int  # steps beyond are not executed (bounded time)
    # A longer step is not grounded: it fails with a reason, so that one pathological step
    # cannot cost minutes (grounding regexes and embeddings grow with the text). The longest
    # step in the shipped plans has 94 characters.
    max_step_chars: int
    # How a plan is read. "strict": today's rules (the `goal` column). "faithful": the reading a
    # person gives it, generic rules only: a step naming a category binds, among instances the
    # text cannot tell apart, to the one the goal still needs; things put down while the agent
    # stands at one spot, or resting on / in one support, are next to each other; putting
    # something in a refrigerator / freezer freezes it. See docs/evaluation.md. "intended": the
    # faithful rules plus those of gala_core/evaluation/intended.py (names that tell instances
    # apart, argument roles, interchangeable instances); see docs/simulator.md.
    reading: str

    def __post_init__(self):
        from gala_core.errors import ConfigError

        choices = {"proximity": ("spot", "room", "any"),
                   "closed_default": ("explicit", "openable"), "reading": READINGS}
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"evaluate.simulator.{key} must be one of {', '.join(allowed)}"
                                  f", got {getattr(self, key)!r}", path="params.yaml")
        if self.hand_capacity is not None and int(self.hand_capacity) < 1:
            raise ConfigError("evaluate.simulator.hand_capacity must be >= 1 or null",
                              path="params.yaml")


def sim_config_from(evaluate_cfg: dict[str, Any]) -> SimConfig:
    """``evaluate.simulator`` (+ ``evaluate.grounding_threshold``) as a checked SimConfig: the
    one reading that both scoring and verifier-guided decoding use, so their rules agree."""
    from gala_core.config import params_from, require

    threshold = require(evaluate_cfg, "grounding_threshold", float, "evaluate")
    return params_from(SimConfig, evaluate_cfg.get("simulator"), "evaluate.simulator",
                       given={"grounding_threshold": threshold})


@dataclass
class WorldState:
    """Mutable symbolic state. ``facts`` holds ``(pred, a)`` and ``(pred, a, b)`` tuples."""

    objects: dict[str, str]
    fixture_room: dict[str, str]
    facts: set[tuple[str, ...]]
    agent_at: str | None = None
    agent_room: str | None = None
    held: list[str] = field(default_factory=list)
    placed: set[str] = field(default_factory=set)
    rooms: frozenset[str] = frozenset()
    openable: frozenset[str] = frozenset()
    toggleable: frozenset[str] = frozenset()
    spot_relation: tuple[str, str] | None = None  # set by walk_to(under_X) / walk_to(near_X)
    agent_spot: str | None = None  # the furniture the agent walked to (fixed until it walks)
    extra_spots: tuple[str, ...] = ()  # walk_to(cabinets): every cabinet is at hand
    faithful: bool = False  # SimConfig.reading in FAITHFUL_READINGS: the derived nextto below
    placed_at: dict[str, str] = field(default_factory=dict)  # object -> agent's spot then
    intended: bool = False  # SimConfig.reading == "intended" (gala_core/evaluation/intended.py)
    # intended reading: a name that told an instance apart -> that instance, for the whole plan
    bound_names: dict[str, str] = field(default_factory=dict)
    receptacles: frozenset[str] = frozenset()  # intended reading: intended.receptacles
    surface_use: dict[str, str] = field(default_factory=dict)  # intended.surface_or_container

    @classmethod
    def from_problem(cls, problem: BddlProblem) -> "WorldState":
        facts: set[tuple[str, ...]] = set()
        for lit in problem.init:
            if lit.positive and lit.atom.predicate != "inroom":
                facts.add((lit.atom.predicate, *lit.atom.args))
        fixture_room = dict(problem.rooms)
        mentioned_open = {a.args[0] for a in _problem_atoms(problem) if a.predicate == "open"}
        mentioned_toggle = {a.args[0] for a in _problem_atoms(problem)
                            if a.predicate == "toggled_on"}
        openable = {o for o, c in problem.objects.items() if _affords(c, "openable")}
        openable |= {o for o in mentioned_open if o in problem.objects}
        toggleable = {o for o, c in problem.objects.items() if _affords(c, "toggleable")}
        toggleable |= {o for o in mentioned_toggle if o in problem.objects}
        state = cls(dict(problem.objects), fixture_room, facts,
                    rooms=frozenset(fixture_room.values()), openable=frozenset(openable),
                    toggleable=frozenset(toggleable))
        for o in problem.objects:
            if problem.objects[o] == "agent.n.01":
                sup = state.support(o)
                state.agent_room = state.room_of(sup[1]) if sup else None
                if sup is not None and sup[1] in problem.objects:
                    # (onfloor agent floor_1): it starts at that floor's spot
                    state.agent_at = state.agent_spot = sup[1]
                state.facts = {f for f in state.facts if not (len(f) == 3 and f[1] == o)}
                state.__dict__["_support"] = None
        return state

    def copy(self) -> "WorldState":
        return WorldState(self.objects, self.fixture_room, set(self.facts), self.agent_at,
                          self.agent_room, list(self.held), set(self.placed), self.rooms,
                          self.openable, self.toggleable, self.spot_relation, self.agent_spot,
                          self.extra_spots, self.faithful, dict(self.placed_at), self.intended,
                          dict(self.bound_names), self.receptacles, self.surface_use)

    # -- queries ------------------------------------------------------------------------------

    def support(self, obj: str) -> tuple[str, str] | None:
        """(relation, support) of the placement of ``obj`` (ontop/inside/onfloor/under)."""
        cache = self.__dict__.setdefault("_support", None)
        if cache is None:
            cache = {}
            for f in sorted(self.facts):
                if len(f) == 3 and f[0] in PLACEMENT:
                    prev = cache.get(f[1])
                    if prev is None or PLACEMENT.index(f[0]) < PLACEMENT.index(prev[0]):
                        cache[f[1]] = (f[0], f[2])
            self.__dict__["_support"] = cache
        return cache.get(obj)


    def ancestors(self, obj: str) -> list[str]:
        """Supports of ``obj``, innermost first (bounded against cycles)."""
        chain, cur = [], obj
        for _ in range(32):
            sup = self.support(cur)
            if sup is None or sup[1] in chain or sup[1] == obj:
                break
            chain.append(sup[1])
            cur = sup[1]
        return chain

    def spot(self, obj: str) -> str:
        """The outermost support of ``obj``: the piece of furniture, or the floor, it is at.

        BDDL gives no finer positions, so the things lying on one floor share one spot.
        """
        if obj in self.held:
            return "<agent>"
        chain = [obj] + self.ancestors(obj)
        return chain[-1]

    def room_of(self, obj: str | None) -> str | None:
        if obj is None:
            return None
        if obj in self.rooms:
            return obj
        if obj in self.held:
            return self.agent_room
        for x in [obj] + self.ancestors(obj):
            if x in self.fixture_room:
                return self.fixture_room[x]
            if x in self.held:
                return self.agent_room
        if self.intended:  # put down by the cabinet (on a counter the BDDL omits): its room
            chain = [obj] + self.ancestors(obj)
            for f in sorted(self.facts):
                if len(f) == 3 and f[0] == "nextto" and f[1] == chain[-1] and f[2] in self.fixture_room:
                    return self.fixture_room[f[2]]
        return None

    def can_reach(self, obj: str, proximity: str = "spot") -> bool:
        """Whether the agent can act on ``obj`` from where it stands.

        In hand, or inside/on something in hand: yes. A floor: yes (the agent can always put
        things down). At a room (``walk_to(kitchen)``): anything in that room. At a spot: the
        objects on, in or under the same piece of furniture, or next to it. ``proximity``
        "room" widens a spot to its room, "any" reaches everything.
        """
        if obj in self.held or proximity == "any":
            return True
        if self.faithful and proximity == "spot":
            proximity = "room"  # a person reads walk_to(table_1) grab(x) as getting x nearby
        if self.objects.get(obj) == "floor.n.01":
            return True
        if any(a in self.held for a in self.ancestors(obj)):
            return True
        at = self.agent_at
        if at is None:
            return False
        if at == obj:
            return True
        if at in self.rooms:
            return self.room_of(obj) == at
        s_obj = self.spot(obj)
        s_at = self.agent_spot or self.spot(at)
        if s_obj in (s_at, at) or s_obj in self.extra_spots:
            return True
        if self.relation("nextto", s_obj, s_at) or self.relation("nextto", obj, at):
            return True
        if proximity == "room":
            r = self.room_of(obj)
            return r is not None and r == (self.room_of(at) or self.agent_room)
        return False

    def closed_container(self, obj: str) -> str | None:
        """The innermost closed openable container ``obj`` is (transitively) inside, if any."""
        cur = obj
        for _ in range(32):
            sup = self.support(cur)
            if sup is None:
                return None
            if sup[0] == "inside" and sup[1] in self.openable and ("open", sup[1]) not in self.facts:
                return sup[1]
            cur = sup[1]
        return None

    def relation(self, rel: str, a: str, b: str) -> bool:
        """Derived relation semantics (see the module docstring)."""
        if rel == "inside":
            return self._inside_chain(a, b)
        if rel == "ontop":
            return ("ontop", a, b) in self.facts
        if rel == "onfloor":
            return ("onfloor", a, b) in self.facts or (
                self.objects.get(b) == "floor.n.01" and ("ontop", a, b) in self.facts)
        if rel == "nextto":
            if a == b:  # BDDL repairs turn "?x next to ?x_1" inside forall ?x into nextto(x, x)
                return True
            if ("nextto", a, b) in self.facts or ("nextto", b, a) in self.facts:
                return True
            sa, sb = self.support(a), self.support(b)
            if sa is not None and sb is not None and sa == sb:
                return True
            # on / in it is also next to it (the bowl in the sink is by the sink)
            if b in self.ancestors(a) or a in self.ancestors(b):
                return True
            if self.faithful:
                return self._side_by_side(a, b)
            return False
        if rel == "touching":
            return (("touching", a, b) in self.facts or ("touching", b, a) in self.facts
                    or ("ontop", a, b) in self.facts or ("ontop", b, a) in self.facts
                    or self.relation("nextto", a, b))
        if rel == "inroom":
            return self.room_of(a) == b
        return (rel, a, b) in self.facts

    def _side_by_side(self, a: str, b: str) -> bool:
        """Faithful reading of ``nextto``: both rest on / in one support (any relation), both
        sit at one piece of furniture, or the plan put both down while standing at one spot."""
        sa, sb = self.support(a), self.support(b)
        if sa is not None and sb is not None and sa[1] == sb[1]:
            return True
        spot_a, spot_b = self.spot(a), self.spot(b)
        if spot_a == spot_b and self.objects.get(spot_a) != "floor.n.01" and spot_a != "<agent>":
            return True
        pa, pb = self.placed_at.get(a), self.placed_at.get(b)
        return pa is not None and pa == pb and a not in self.held and b not in self.held

    def _inside_chain(self, a: str, b: str) -> bool:
        """True when the link of ``a``'s support chain that arrives at ``b`` is ``inside``."""
        cur, seen = a, {a}
        for _ in range(32):
            sup = self.support(cur)
            if sup is None or sup[1] in seen:
                return False
            if sup[1] == b:
                return sup[0] == "inside"
            seen.add(sup[1])
            cur = sup[1]
        return False

    def holds(self, atom: Atom) -> bool:
        """Truth of a ground goal atom in this state."""
        if len(atom.args) == 1:
            (x,) = atom.args
            if atom.predicate == "open":
                return ("open", x) in self.facts
            return (atom.predicate, x) in self.facts
        if len(atom.args) == 2:
            return self.relation(atom.predicate, *atom.args)
        return False

    # -- mutations ----------------------------------------------------------------------------

    def detach(self, obj: str) -> None:
        self.__dict__["_support"] = None
        self.facts = {f for f in self.facts
                      if not (len(f) == 3 and (f[1] == obj or (f[0] in SYMMETRIC and f[2] == obj)))}

    def put(self, obj: str, rel: str, target: str) -> None:
        self.detach(obj)
        if obj in self.held:
            self.held.remove(obj)
        self.facts.add((rel, obj, target))
        self.__dict__["_support"] = None
        self.placed.add(obj)
        if self.faithful:
            self.placed_at[obj] = self.agent_spot or self.agent_at or target
            if rel == "inside" and _affords(self.objects.get(target, ""), "cold_source"):
                self.facts.add(("frozen", obj))

    def lay_on(self, obj: str, target: str) -> None:
        """The effect of laying a tool *on* ``target`` (only on: a rag put next to the stove,
        or on the counter the stove stands on, does not clean the stove)."""
        if target not in self.objects or target == obj:
            return
        if self.faithful and _affords(self.objects.get(obj, ""), "cleaning_tool"):
            # "place the rag on the high chair": the annotators' way of writing a wipe
            self.facts.discard(("dusty", target))
            self.facts.discard(("stained", target))
        if (self.intended and _affords(self.objects.get(obj, ""), "slicer")
                and target not in self.fixture_room):
            # "place_on_top(peach, knife)": laying a knife on a thing is how they write a cut
            self.facts.add(("sliced", target))

    def floor_of_room(self, room: str | None) -> str | None:
        floors = [o for o, c in self.objects.items() if c == "floor.n.01"]
        for f in floors:
            if self.fixture_room.get(f) == room:
                return f
        return floors[0] if floors else None


def _problem_atoms(problem: BddlProblem) -> Iterable[Atom]:
    from gala_core.data.bddl import atoms

    for lit in problem.init:
        yield lit.atom
    yield from atoms(problem.goal)


def _words_of(category: str) -> list[str]:
    lemma = category.split(".n.")[0].lower()
    return [lemma] + lemma.split("_")


def _has_word(category: str, words: frozenset[str]) -> bool:
    return any(w in words for w in _words_of(category))


def _fallback_words() -> dict[str, frozenset[str]]:
    return {"openable": OPENABLE_WORDS, "toggleable": TOGGLEABLE_WORDS, "heat_source": HEAT_WORDS,
            "water_source": WATER_WORDS, "cold_source": COLD_WORDS, "slicer": SLICER_WORDS,
            "cleaning_tool": CLEANER_WORDS}


def _affords(category: str, kind: str) -> bool:
    """Whether ``category`` has affordance ``kind`` (a key of :func:`_fallback_words`): the
    taxonomy's ability where it covers the synset, the lemma words otherwise."""
    if taxonomy.covers(category):
        if kind == "cleaning_tool":
            return taxonomy.is_cleaning_tool(category)
        return taxonomy.has_ability(category, kind)
    return _has_word(category, _fallback_words()[kind])


# --------------------------------------------------------------------------------------------
# Execution


@dataclass
class _Ctx:
    state: WorldState
    config: SimConfig
    step: Step
    obj: Grounding | None = None
    target: Grounding | None = None
    tool: Grounding | None = None
    spatial: tuple[str, str] | None = None  # (relation, anchor) of a target like under_table
    failed: str | None = None  # the precondition that failed (a CHECKS name), or "effect"


def _inst(g: Grounding | None) -> str | None:
    return g.instance if g is not None else None


# -- preconditions: one function per name of a Rule's ``pre``; None = holds, else the reason --


def _pre_obj_grounded(c: _Ctx) -> str | None:
    if c.obj is None:
        return "no object given"
    if c.obj.instance is None:
        return f"unknown object '{c.obj.arg}': {c.obj.reason}"
    return None


def _pre_scene_obj_grounded(c: _Ctx) -> str | None:
    # open(door), switch_on(faucet): the BDDL lists task objects only; an undeclared
    # scene object is accepted when the planner names one, and changes nothing.
    if c.obj is None:
        return "no object given"
    if c.obj.instance is None and not c.config.undeclared_scene_objects:
        return f"unknown object '{c.obj.arg}': {c.obj.reason}"
    return None


def _pre_target_grounded(c: _Ctx) -> str | None:
    if c.target is None:
        return "no target given" if c.state.agent_at is None else None
    if c.target.instance is None and not (c.config.undeclared_scene_objects
                                          and not c.target.is_room):
        return f"unknown target '{c.target.arg}': {c.target.reason}"
    return None


def _reach_reason(c: _Ctx, g: Grounding | None) -> str | None:
    x = _inst(g)
    if x is None or (g is not None and g.is_room):
        return None
    s = c.state
    return None if s.can_reach(x, c.config.proximity) else (
        f"{x} is not within reach of the agent (at {s.agent_at})")


def _pre_obj_reachable(c: _Ctx) -> str | None:
    return _reach_reason(c, c.obj)


def _pre_target_reachable(c: _Ctx) -> str | None:
    return _reach_reason(c, c.target)


def _pre_tool_reachable(c: _Ctx) -> str | None:
    s, tl = c.state, _inst(c.tool)
    if c.tool is not None and tl is None:
        return None  # an unknown tool argument is ignored (e.g. "water")
    if tl is not None and not s.can_reach(tl, c.config.proximity) and not (
            s.room_of(tl) is not None and s.room_of(tl) == s.agent_room):
        return f"tool {tl} is not within reach"
    return None


def _pre_obj_movable(c: _Ctx) -> str | None:
    s, o = c.state, _inst(c.obj)
    if c.obj.is_room or s.objects.get(o) in ("floor.n.01", "agent.n.01") or o in s.fixture_room:
        return f"{o} is a fixture and cannot be picked up"
    return None


def _pre_obj_not_in_closed(c: _Ctx) -> str | None:
    if not c.config.require_open:
        return None
    o = _inst(c.obj)
    box = c.state.closed_container(o)
    return f"{o} is inside closed {box}" if box else None


def _pre_hand_free(c: _Ctx) -> str | None:
    s, o = c.state, _inst(c.obj)
    if o in s.held:
        return None
    cap = c.config.hand_capacity
    full = cap is not None and len(s.held) >= cap
    return f"hands full (holding {', '.join(s.held)})" if full else None


def _pre_obj_held(c: _Ctx) -> str | None:
    s, cfg, o = c.state, c.config, _inst(c.obj)
    if o in s.held:
        return None
    if (cfg.implicit_grab and o not in s.fixture_room and s.can_reach(o, cfg.proximity)
            and s.objects.get(o) not in ("floor.n.01", "agent.n.01")
            and not (cfg.require_open and s.closed_container(o))):
        return None  # picked up on the way: annotators often skip grab()
    return f"not holding {o}"


def _pre_target_not_obj(c: _Ctx) -> str | None:
    o, t = _inst(c.obj), _inst(c.target)
    return f"cannot place {o} relative to itself" if t == o else None


def _pre_target_open(c: _Ctx) -> str | None:
    s, t = c.state, _inst(c.target)
    if not c.config.require_open or t is None or c.spatial is not None:
        return None
    return f"{t} is closed" if t in s.openable and ("open", t) not in s.facts else None


def _pre_obj_openable(c: _Ctx) -> str | None:
    if not c.config.strict_affordances:
        return None
    s, o = c.state, _inst(c.obj)
    ok = o in s.openable or o in s.fixture_room and _affords(s.objects[o], "openable")
    return None if ok else f"{o} cannot be opened or closed"


def _pre_obj_toggleable(c: _Ctx) -> str | None:
    if not c.config.strict_affordances:
        return None
    o = _inst(c.obj)
    return None if o in c.state.toggleable else f"{o} cannot be switched on or off"


def _pre_clean_tool(c: _Ctx) -> str | None:
    if not c.config.clean_needs_tool:
        return None
    return None if _tool_near(c, "cleaning_tool") else (
        f"no cleaning tool within reach to clean {_inst(c.obj)}")


def _pre_slice_tool(c: _Ctx) -> str | None:
    if not c.config.slice_needs_tool:
        return None
    return None if _tool_near(c, "slicer") else f"no knife within reach to slice {_inst(c.obj)}"


#: Precondition name (as a Rule's ``pre`` lists it) -> its check.
CHECKS: dict[str, Callable[[_Ctx], str | None]] = {
    "obj_grounded": _pre_obj_grounded, "scene_obj_grounded": _pre_scene_obj_grounded,
    "target_grounded": _pre_target_grounded, "obj_reachable": _pre_obj_reachable,
    "target_reachable": _pre_target_reachable, "tool_reachable": _pre_tool_reachable,
    "obj_movable": _pre_obj_movable, "obj_not_in_closed": _pre_obj_not_in_closed,
    "hand_free": _pre_hand_free, "obj_held": _pre_obj_held,
    "target_not_obj": _pre_target_not_obj, "target_open": _pre_target_open,
    "obj_openable": _pre_obj_openable, "obj_toggleable": _pre_obj_toggleable,
    "clean_tool": _pre_clean_tool, "slice_tool": _pre_slice_tool,
}
PRECONDITIONS = tuple(CHECKS)


def _check(name: str, c: _Ctx) -> str | None:
    """Run precondition ``name``; None when it holds, else the reason."""
    if name not in CHECKS:
        raise KeyError(f"unknown precondition {name!r}")
    return CHECKS[name](c)


def _tool_near(c: _Ctx, kind: str) -> bool:
    s = c.state
    if c.tool is not None and c.tool.instance and _affords(s.objects.get(c.tool.instance, ""), kind):
        return True
    return any(_affords(s.objects[h], kind) for h in s.held)


# -- effects: one function per Rule ``kind``, run after every precondition held -----------------


def _put_down_by_anchor(c: _Ctx) -> None:
    """place_inside(modem, under_table): on the floor there, in that relation to the anchor."""
    s, o = c.state, _inst(c.obj)
    rel, anchor = c.spatial
    floor = s.floor_of_room(s.room_of(anchor) or s.agent_room)
    if floor is not None and floor != o:
        s.put(o, "onfloor", floor)
    else:
        s.detach(o)
        if o in s.held:
            s.held.remove(o)
        s.placed.add(o)
    s.facts.add((rel, o, anchor))
    _after_place(s, o)


def _effect_navigate(rule: Rule, c: _Ctx) -> None:
    s, o = c.state, _inst(c.obj)
    if o is None:
        return  # an unknown place: the agent's position is not known better than before
    s.agent_at = o
    s.agent_room = s.room_of(o) or s.agent_room
    # Where the agent stands does not move when it picks the object up afterwards.
    s.agent_spot = s.spot(o) if o and o not in s.rooms and o not in s.held else None
    s.extra_spots = tuple(dict.fromkeys(s.spot(m) for m in c.obj.group if m not in s.held)
                          ) if c.obj is not None and len(c.obj.group) > 1 else ()
    arg = c.step.args[0].lower() if c.step.args else ""
    rel = next((r for p, r in _SPATIAL_PREFIXES if arg.startswith(p)), None)
    s.spot_relation = (rel, o) if rel and o else None
    if s.spot_relation is None and c.spatial is not None:  # intended: walk_to(floor_under_table)
        s.spot_relation = c.spatial


def _effect_grab(rule: Rule, c: _Ctx) -> None:
    s, o = c.state, _inst(c.obj)
    if o not in s.held:
        s.detach(o)
        s.held.append(o)


def _effect_place(rule: Rule, c: _Ctx) -> None:
    s, o, t = c.state, _inst(c.obj), _inst(c.target)
    if c.spatial is not None:
        _put_down_by_anchor(c)
        return
    if c.target is not None and t is None:
        # onto an undeclared surface ("countertop" missing from the BDDL): put down here
        s.put(o, "nextto", s.agent_spot or s.agent_at or o)
        s.facts.discard(("nextto", o, o))
        return
    rel = rule.param
    target = t if t is not None else s.agent_at
    if s.intended and rel in ("ontop", "inside"):  # things go on a plate, in a basket
        rel = s.surface_use.get(s.objects.get(target or "", ""), rel)
    if c.target is not None and c.target.is_room:
        target = s.floor_of_room(t)
        rel = "onfloor"
    if s.objects.get(target) == "floor.n.01" and rel in ("ontop", "nextto"):
        rel = "onfloor"
    if rel == "nextto":
        sup = s.support(target)
        s.put(o, sup[0] if sup else "onfloor", sup[1] if sup else (s.floor_of_room(s.agent_room) or target))
        s.facts.add(("nextto", o, target))
    else:
        s.put(o, rel, target)
        if rule.param == "ontop" and target == t:
            s.lay_on(o, t)  # place_on_top: laid on the named target itself
    if rel == "onfloor":
        _spot_relation(s, o)
    _near_agent_spot(s, o, target)
    _after_place(s, o)


def _effect_place_floor(rule: Rule, c: _Ctx) -> None:
    s, o, t = c.state, _inst(c.obj), _inst(c.target)
    if c.spatial is not None:
        _put_down_by_anchor(c)
        return
    floor = t if (t and s.objects.get(t) == "floor.n.01") else s.floor_of_room(
        t if (c.target is not None and c.target.is_room) else (
            s.room_of(t) if t else s.agent_room) or s.agent_room)
    if floor is None:
        s.held.remove(o)
        s.placed.add(o)
    else:
        s.put(o, "onfloor", floor)
    near = t if (t and t in s.objects and s.objects.get(t) != "floor.n.01") else None
    if near:  # place_on_floor(door, lamp): on the floor by the door
        s.facts.add(("nextto", o, near))
    _spot_relation(s, o)
    _near_agent_spot(s, o, near)


def _effect_set(rule: Rule, c: _Ctx) -> None:
    c.state.facts.add((rule.param, _inst(c.obj)))
    if _opens_water(rule, c):  # intended: open(faucet) turns the water on
        c.state.facts.add(("toggled_on", _inst(c.obj)))
        _apply_appliance(c.state, _inst(c.obj))


def _effect_unset(rule: Rule, c: _Ctx) -> None:
    c.state.facts.discard((rule.param, _inst(c.obj)))
    if _opens_water(rule, c):  # intended: close(faucet) turns it off
        c.state.facts.discard(("toggled_on", _inst(c.obj)))


def _opens_water(rule: Rule, c: _Ctx) -> bool:
    return (c.state.intended and rule.param == "open"
            and _affords(c.state.objects.get(_inst(c.obj), ""), "water_source"))


def _effect_toggle_on(rule: Rule, c: _Ctx) -> None:
    o = _inst(c.obj)
    c.state.facts.add(("toggled_on", o))
    _apply_appliance(c.state, o)


def _effect_clean(rule: Rule, c: _Ctx) -> None:
    o = _inst(c.obj)
    c.state.facts.discard(("dusty", o))
    if "not stained" in rule.effect:
        c.state.facts.discard(("stained", o))


def _effect_pour(rule: Rule, c: _Ctx) -> None:
    t = _inst(c.target)
    if t is not None:
        c.state.facts.add(("soaked", t))


def _effect_empty(rule: Rule, c: _Ctx) -> None:
    s, o, dest = c.state, _inst(c.obj), _inst(c.target)
    for f in list(s.facts):
        if len(f) == 3 and f[0] == "inside" and f[2] == o:
            if dest is not None:
                s.put(f[1], "inside", dest)
            else:
                sup = s.support(o)
                if sup:
                    s.put(f[1], sup[0], sup[1])


def _effect_apply(rule: Rule, c: _Ctx) -> None:
    t = _inst(c.target)
    if t is not None:
        c.state.facts.discard(("dusty", t))
        c.state.facts.discard(("stained", t))


def _effect_wait(rule: Rule, c: _Ctx) -> None:
    s = c.state
    for f in list(s.facts):
        if f[0] == "frozen" and not any(_affords(s.objects.get(a, ""), "cold_source")
                                        for a in s.ancestors(f[1])):
            s.facts.discard(f)


def _effect_noop(rule: Rule, c: _Ctx) -> None:
    return None


#: Rule ``kind`` -> its effect.
EFFECTS: dict[str, Callable[[Rule, _Ctx], None]] = {
    "navigate": _effect_navigate, "grab": _effect_grab, "place": _effect_place,
    "place_floor": _effect_place_floor, "set": _effect_set, "unset": _effect_unset,
    "toggle_on": _effect_toggle_on, "clean": _effect_clean, "pour": _effect_pour,
    "empty": _effect_empty, "apply": _effect_apply, "wait": _effect_wait, "noop": _effect_noop,
}


def _effect(rule: Rule, c: _Ctx) -> None:
    if _inst(c.obj) is None and rule.kind != "navigate":
        return  # an undeclared scene object (open(door)): accepted, no modelled effect
    EFFECTS[rule.kind](rule, c)


_SPATIAL_PREFIXES = (("under_", "under"), ("underneath_", "under"), ("below_", "under"),
                     ("beneath_", "under"), ("next_to_", "nextto"), ("near_", "nextto"),
                     ("beside_", "nextto"), ("by_", "nextto"))


def _spot_relation(s: WorldState, o: str) -> None:
    """After walk_to(under_table), an object put on the floor is under the table."""
    if s.spot_relation and s.spot_relation[1] != o:
        rel, anchor = s.spot_relation
        s.facts.add((rel, o, anchor))


def _near_agent_spot(s: WorldState, o: str, target: str | None) -> None:
    """An object put down while the agent stands at X ends up next to X."""
    at = s.agent_at
    if (at and at != o and at != target and at in s.objects and at not in s.held
            and s.objects.get(at) not in ("floor.n.01", "agent.n.01")):
        s.facts.add(("nextto", o, at))


def _after_place(s: WorldState, o: str) -> None:
    """Placing into / onto a running appliance has the appliance's effect."""
    for a in s.ancestors(o):
        if ("toggled_on", a) in s.facts:
            _apply_appliance(s, a)
            break


def _apply_appliance(s: WorldState, app: str) -> None:
    cat = s.objects.get(app, "")
    contents = [x for x in s.objects if app in s.ancestors(x)]
    if _affords(cat, "heat_source"):
        for x in contents:
            s.facts.add(("cooked", x))
            if any(_has_word(s.objects.get(a, ""), VESSEL_WORDS) for a in s.ancestors(x)):
                s.facts.add(("soaked", x))
    if _affords(cat, "water_source"):
        for x in contents:
            s.facts.add(("soaked", x))
            s.facts.discard(("stained", x))
    if s.intended and _has_word(cat, WASHER_WORDS):
        for x in contents:  # a running dishwasher / washing machine washes what is in it
            s.facts.discard(("stained", x))
            s.facts.discard(("dusty", x))


_SPATIAL_TARGET_RE = re.compile(
    r"^(?:(?P<head>.+?)_)?(?P<rel>under|underneath|below|beneath|near|next_to|beside|by|"
    r"touching)_(?P<anchor>.+?)(?:_(?:area|space|spot|location|place))?$")
MAX_SPATIAL_CHARS = 200  # a walk target longer than this is no spatial name (bounded regex)
_SPATIAL_RELATION = {"under": "under", "underneath": "under", "below": "under",
                     "beneath": "under", "touching": "touching"}


def _bind_spatial_target(args: list[str], gs: list[Grounding], state: WorldState,
                         grounder: Grounder, c: _Ctx) -> bool:
    """``place_inside(modem, under_table)``, ``place_on_top(lamp_near_door)``,
    ``place_on_top(rag, floor_next_to_sink)``: a target that names a place by its relation to
    an anchor object. Binds the object and ``c.spatial`` = (relation, anchor)."""
    for ti in range(len(args) - 1, -1, -1):
        m = _SPATIAL_TARGET_RE.match(normalise_text(args[ti]))
        if not m:
            continue
        anchor = grounder.resolve(m.group("anchor"), state, role="target")
        if anchor.instance is None or anchor.is_room:
            continue
        head = m.group("head")
        others = [g for i, g in enumerate(gs) if i != ti]
        if (others and head and c.config.reading in FAITHFUL_READINGS
                and gs[ti].instance in state.held
                and not any(g.instance in state.held for g in others)):
            # place_on_top(table_2, gym_shoe_under_table): the held shoe, named by where it
            # was, is the object; the other argument is the target
            continue
        if others:
            obj = others[0] if others[0].instance in state.held or not any(
                g.instance in state.held for g in others) else next(
                g for g in others if g.instance in state.held)
        elif head and head != "floor" and gs[ti].instance in state.held:
            obj = gs[ti]  # place_on_top(lamp_near_door): the head is the held lamp
        elif state.held:
            obj = Grounding(args[ti], state.held[-1], "held-last")
        else:
            continue
        c.obj = obj
        c.target = anchor
        c.spatial = (_SPATIAL_RELATION.get(m.group("rel"), "nextto"), anchor.instance)
        return True
    return False


def _bind(rule: Rule, step: Step, state: WorldState, grounder: Grounder, c: _Ctx) -> None:
    """Ground the step's arguments into object / target / tool."""
    args = list(step.args)
    k = rule.kind
    if not args:
        return
    if k in ("place", "place_floor"):
        _bind_place(rule, step, state, grounder, c)
        return
    if k in ("pour", "empty", "apply"):
        c.obj = grounder.resolve(args[0], state, role="held" if k == "pour" else "any")
        if len(args) > 1:
            c.target = grounder.resolve(args[1], state, role="target")
        return
    role = "grab" if k == "grab" else ("any" if k == "navigate" else "target")
    gs = [grounder.resolve(a, state, role=role) for a in args]
    if k == "navigate" and state.intended:
        c.spatial = _walk_relation(args[0], state, grounder)
    if len(gs) > 1 and k not in ("navigate", "grab"):
        # verb(target, tool) or verb(tool, target): the tool is the held / cleaning-like one
        held = [i for i, g in enumerate(gs) if g.instance in state.held]
        ti = 0
        if held and held[0] == 0 and len(gs) == 2 and gs[1].instance is not None:
            ti = 1
        c.obj = gs[ti]
        c.tool = gs[1 - ti] if len(gs) == 2 else gs[1]
        if state.intended or "tool_reachable" in rule.pre:
            # a tool verb's tool is the argument with the tool's ability in the taxonomy
            # (clean(shoe, rag) with the shoe in hand cleans the shoe), under every reading
            _tool_by_kind(gs, state, c)
    else:
        c.obj = gs[0]


def _bind_place(rule: Rule, step: Step, state: WorldState, grounder: Grounder, c: _Ctx) -> None:
    args = list(step.args)
    gs = [grounder.resolve(a, state, role="held") for a in args]
    held = [i for i, g in enumerate(gs) if g.instance in state.held]
    if _bind_spatial_target(args, gs, state, grounder, c):
        return
    if len(args) == 1:
        if gs[0].instance not in state.held and state.held and rule.kind == "place":
            # place_on_top(countertop): put what is in hand there
            c.obj = Grounding(args[0], state.held[-1], "held-last")
            c.target = grounder.resolve(args[0], state, role="target")
        else:
            c.obj = gs[0]
            if state.intended:  # place_under_table(modem): the verb names the target
                c.target = _target_in_verb(step, state, grounder)
        return
    # ActPlan-1K writes place_inside(target, object); accept either order by what is held
    oi = len(args) - 1 if (not held or len(args) - 1 in held) else held[0]
    if state.intended and len(args) == 2 and len(held) != 1:
        oi = _object_by_receptacle(gs, state, oi)
    if len(args) == 2 and not _movable(state, gs[oi]) and _movable(state, gs[1 - oi]):
        oi = 1 - oi  # place_on_top(detergent, floor): a floor (room, fixture) is never moved
    ti = 0 if oi != 0 else 1
    c.obj = gs[oi]
    c.target = grounder.resolve(args[ti], state, role="target")


def _movable(state: WorldState, g: Grounding) -> bool:
    """Whether a grounded argument can be the moved object (what ``obj_movable`` allows)."""
    o = g.instance
    return (o is not None and not g.is_room and o not in state.fixture_room
            and state.objects.get(o) not in ("floor.n.01", "agent.n.01"))


def _object_by_receptacle(gs: list[Grounding], state: WorldState, default: int) -> int:
    """Intended reading, two objects both in hand (or neither): the one the problem uses as a
    container or surface is the target (``place_inside(book, carton)``)."""
    box = [i for i, g in enumerate(gs) if g.instance in state.receptacles]
    return 1 - box[0] if len(box) == 1 else default


def _tool_by_kind(gs: list[Grounding], state: WorldState, c: _Ctx) -> None:
    """Of a tool verb's arguments, the cleaning / cutting tool (taxonomy ability) is the tool
    and the other one the object, whichever is in hand (``clean(shoe, rag)`` with the shoe in
    hand cleans the shoe); every reading for the verbs that take a tool, the intended reading
    for every two-argument verb."""
    def tool_like(g: Grounding) -> bool:
        cat = state.objects.get(g.instance or "", "")
        return _affords(cat, "cleaning_tool") or _affords(cat, "slicer")

    tools = [g for g in gs if g.instance is not None and tool_like(g)]
    things = [g for g in gs if g.instance is not None and not tool_like(g)]
    if tools and things:
        c.obj, c.tool = things[0], tools[0]


def _target_in_verb(step: Step, state: WorldState, grounder: Grounder) -> Grounding | None:
    """``place_under_table(modem)``: the words after the canonical verb name the target."""
    spelled = step.raw.split("(", 1)[0].strip().lower().replace("-", "_").replace(" ", "_")
    rest = spelled[len(step.verb) + 1:] if spelled.startswith(step.verb + "_") else ""
    if not rest:
        return None
    g = grounder.resolve(rest, state, role="target")
    return g if g.instance is not None else None


def _walk_relation(arg: str, state: WorldState, grounder: Grounder) -> tuple[str, str] | None:
    """``walk_to(floor_under_table)``: the agent stands under the table (the next thing put
    on the floor is under it), as ``walk_to(under_table)`` already reads."""
    m = _SPATIAL_TARGET_RE.match(normalise_text(arg)[:MAX_SPATIAL_CHARS])
    if not m or not m.group("head"):
        return None
    anchor = grounder.resolve(m.group("anchor"), state, role="target")
    if anchor.instance is None or anchor.is_room:
        return None
    return _SPATIAL_RELATION.get(m.group("rel"), "nextto"), anchor.instance


@dataclass
class SimulationResult:
    """Outcome of simulating one plan.

    ``executable[i]`` says whether step ``i`` executed; ``trace[i]`` is its record (step text,
    canonical verb, grounding records, ok, reason); ``first_failure`` is ``(index, reason)`` of
    the first failing step or None; ``goal_satisfied`` is Corr; ``unsatisfied`` lists the failing
    top-level goal conjuncts.
    """

    executable: list[bool]
    trace: list[dict[str, Any]]
    final_state: WorldState
    first_failure: tuple[int, str] | None
    goal_satisfied: bool
    unsatisfied: list[str]
    seconds: float = 0.0

    @property
    def exec_score(self) -> float:
        return exec_score(self)

    @property
    def fully_executable(self) -> bool:
        return all(self.executable)


def exec_score(result: SimulationResult) -> float:
    """Share of steps that executed (1.0 for an empty plan: nothing failed)."""
    return sum(result.executable) / len(result.executable) if result.executable else 1.0


def _apply(rule: Rule, c: _Ctx) -> str | None:
    """Check the rule's preconditions, then apply its effect; the failure reason or None."""
    for pre in rule.pre:
        reason = _check(pre, c)
        if reason:
            c.failed = pre
            return reason
    snapshot = c.state.copy()
    try:
        _effect(rule, c)
    except Exception as exc:  # an effect bug must not crash a run
        c.state.__dict__.update(snapshot.__dict__)
        c.state.__dict__["_support"] = None
        c.failed = "effect"
        return f"internal error applying effect: {exc!r}"
    return None


def execute_step(state: WorldState, step: Step, grounder: Grounder, config: SimConfig, *,
                 index: int = 0) -> dict[str, Any]:
    """Execute one parsed step on ``state`` in place; return its trace record.

    The record holds the step text, canonical verb, rule kind, grounding records, ``ok`` and,
    when the step failed (state unchanged), ``reason`` and ``check``: the precondition that
    failed (a :data:`CHECKS` name), ``verb`` (no known verb), ``effect`` or ``error``. :func:`simulate` runs this per step; a
    planner searching over states (``gala_core.benchmarks.demo.planner``) calls it on copies.
    """
    rec: dict[str, Any] = {"index": index, "raw": step.raw, "verb": step.verb,
                           "known": step.known}
    reason, check = None, "verb"
    if not step.verb:
        reason = "not an action (no verb(args) call)"
    elif not step.known or step.verb not in RULES:
        reason = f"unknown verb '{step.verb}'"
    else:
        rule = RULES[step.verb]
        rec["rule"] = rule.kind
        c = _Ctx(state, config, step)
        try:
            _bind(rule, step, state, grounder, c)
            rec["args"] = [g.record() for g in (c.obj, c.target, c.tool) if g is not None]
            if c.obj is not None and len(c.obj.group) > 1 and rule.kind != "navigate":
                # "grab(strawberries)": the step acts on every instance it can
                ctxs = [_Ctx(state, config, step, Grounding(
                    c.obj.arg, m, c.obj.how, category=c.obj.category), c.target, c.tool)
                    for m in c.obj.group]
                reasons = [_apply(rule, m) for m in ctxs]
                reason = None if any(r is None for r in reasons) else reasons[0]
                check = ctxs[0].failed
            else:
                reason = _apply(rule, c)
                check = c.failed
        except Exception as exc:  # grounding / checks on odd input
            reason, check = f"internal error: {exc!r}", "error"
    rec["ok"] = reason is None
    if reason:
        rec["reason"] = reason
        rec["check"] = check
    return rec


def _untold_categories(problem: BddlProblem, steps: Sequence[Step], grounder: Grounder
                       ) -> set[str]:
    """Categories with several instances that no argument of the plan tells apart (by an
    index or an instance name) and that no verb of the plan acts on as often as there are
    instances: their bare name stands for all of them (faithful reading)."""
    counts: dict[str, int] = {}
    for cat in problem.objects.values():
        counts[cat] = counts.get(cat, 0) + 1
    told: set[str] = set()
    uses: dict[tuple[str, str], int] = {}
    for step in steps[:500]:
        if step.verb in ("walk_to", ""):
            continue
        for arg in step.args:
            g = grounder.resolve(arg, None, role="any")
            if g.instance is None or g.category is None:
                continue
            uses[(g.category, step.verb)] = uses.get((g.category, step.verb), 0) + 1
            if "index" in g.how or g.how.startswith("instance") or "synset" in g.how:
                told.add(g.category)
    # "grab(cookie)" once per cookie is one cookie a step; a verb used on a category fewer
    # times than it has instances ("clean(plate)" once, four plates): all of them
    most: dict[str, int] = {}
    for (cat, _verb), n in uses.items():
        most[cat] = max(most.get(cat, 0), n)
    return {c for c, n in most.items() if c not in told and n < counts.get(c, 0)}


def initial_state(problem: BddlProblem, config: SimConfig) -> WorldState:
    """The ``:init`` state as :func:`simulate` starts from it (``closed_default`` applied)."""
    state = WorldState.from_problem(problem)
    state.faithful = config.reading in FAITHFUL_READINGS
    state.intended = config.reading == "intended"
    if state.intended:
        state.receptacles = receptacles(problem)
        state.surface_use = surface_or_container(problem)
    if config.closed_default == "explicit":
        explicit = {lit.atom.args[0] for lit in problem.init
                    if lit.atom.predicate == "open" and lit.atom.args}
        state.openable = frozenset(explicit | {a.args[0] for a in _problem_atoms(problem)
                                               if a.predicate == "open" and a.args})
    return state


def simulate(problem: BddlProblem, plan_steps: Sequence[Step] | str | Sequence[str], *,
             config: SimConfig, grounder: Grounder | None = None,
             embedder: Any = None) -> SimulationResult:
    """Execute a plan from the problem's ``:init`` and evaluate its ``:goal``.

    ``plan_steps``: parsed steps, plan text, or raw step strings. ``grounder`` defaults to a
    :class:`Grounder` over ``problem`` with ``embedder`` and ``config.grounding_threshold``.
    Never raises on bad plan input: every step gets a trace record with a reason.
    """
    t0 = time.perf_counter()
    cfg = config
    steps = list(plan_steps) if plan_steps and isinstance(plan_steps[0], Step) else parse_plan(plan_steps or [])  # type: ignore[index,arg-type]
    grounder = grounder or Grounder(problem, embedder=embedder, threshold=cfg.grounding_threshold)
    if cfg.reading in FAITHFUL_READINGS and not grounder.goal_literals:
        from gala_core.evaluation.goals import goal_literals

        grounder.goal_literals = goal_literals(problem.goal, problem.objects)
        grounder.group_categories = _untold_categories(problem, steps, grounder)
    grounder.intended = cfg.reading == "intended"
    state = initial_state(problem, cfg)
    grounder.initial = state.copy()
    grounder.plan_texts = frozenset(normalise_text(a)[:MAX_SPATIAL_CHARS]
                                    for step in steps[:500] for a in step.args)
    executable: list[bool] = []
    trace: list[dict[str, Any]] = []
    first: tuple[int, str] | None = None
    for i, step in enumerate(steps):
        if i >= cfg.max_steps:
            rec = {"index": i, "raw": step.raw[:cfg.max_step_chars], "verb": step.verb,
                   "known": step.known, "ok": False,
                   "reason": f"step limit {cfg.max_steps} reached", "check": "limit"}
        elif len(step.raw) > cfg.max_step_chars:
            # bounded cost per step: a runaway step is not grounded (that is what costs)
            rec = {"index": i, "raw": step.raw[:cfg.max_step_chars]
                   + f"... ({len(step.raw)} characters)", "verb": step.verb[:cfg.max_step_chars],
                   "known": step.known, "ok": False, "check": "limit",
                   "reason": (f"step of {len(step.raw)} characters is longer than "
                              f"max_step_chars={cfg.max_step_chars}; not grounded")}
        else:
            rec = execute_step(state, step, grounder, cfg, index=i)
        if not rec["ok"] and first is None:
            first = (i, rec["reason"])
        executable.append(rec["ok"])
        trace.append(rec)
    ok = goal_holds(problem.goal, problem.objects, state.holds)
    if not ok and cfg.reading == "intended":
        # instances the goal names one by one but that started alike may be swapped
        ok = goal_holds_renamed(problem.goal, problem.objects, state.holds,
                                interchangeable(problem))
    unsat = [] if ok else unsatisfied_conjuncts(problem.goal, problem.objects, state.holds)
    return SimulationResult(executable, trace, state, first, ok, unsat,
                            time.perf_counter() - t0)


__all__ = ["RULES", "Rule", "SimConfig", "WorldState", "SimulationResult", "simulate",
           "execute_step", "initial_state", "exec_score", "PRECONDITIONS", "CHECKS",
           "EFFECTS"]


def rules_markdown() -> str:
    """The rule table as Markdown (docs/simulator.md embeds it; a test keeps them equal)."""
    from gala_core.data.plans import VERB_TABLE

    lines = ["| verb | also written | kind | preconditions (checked in order) | effect |",
             "|---|---|---|---|---|"]
    for verb, rule in RULES.items():
        spellings = ", ".join(VERB_TABLE.get(verb, ()))
        pre = ", ".join(rule.pre) or "-"
        lines.append(f"| `{verb}` | {spellings} | {rule.kind} | {pre} | {rule.effect} |")
    return "\n".join(lines) + "\n"
