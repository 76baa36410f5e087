"""Symbolic executor for ALFRED's high-level actions, and the task types' goals.

ALFRED plans are sequences of ten high-level actions over object *types* (``PickupObject(apple)``),
the level of ALFWorld's PDDL domain (``reference/alfred.pddl``). The executor runs a plan from
the trial's initial scene (:mod:`gala_core.benchmarks.alfred.scene`: real positions, toggles) and
scores it as on ActPlan-1K:

- **Exec** = executable steps / steps. A step that cannot execute leaves the state unchanged
  and is recorded with its reason; an empty plan scores 0.
- **goal** (reported as ``corr``: on ALFRED the judge is the goal check, the benchmark's own
  definition of success) = 1 when the task type's goal over ``pddl_params`` holds at the end.
- **LCS** against the expert plan, as on ActPlan-1K (computed by the caller).

Preconditions and effects (ALFWorld's PDDL, with ALFRED's high-level semantics):

============== ===================================================================================
GotoLocation   the target type exists in the scene; the agent stands at one of its instances
PickupObject   hand empty; an instance within reach, not inside a closed receptacle
PutObject      holding an object of the first argument's type; the receptacle is where the agent
               stands, or a movable receptacle within reach; open if openable; it can hold it
OpenObject     an openable receptacle where the agent stands, closed (CloseObject: open)
ToggleObject   a toggleable where the agent stands or within reach; flips on / off
SliceObject    a sliceable within reach, not yet sliced, a knife or butter knife in hand
CleanObject    holding the object, standing at a sink basin (HeatObject: microwave; CoolObject:
               fridge); sets clean (hot, clearing cool; cool, clearing hot)
============== ===================================================================================

*Where the agent stands* is type level, as ALFRED's plans are: ``GotoLocation(countertop)``
puts the agent at one of the countertops. Which instance a type-level step binds (which
countertop, which of four tomatoes) is left open: a beam search tries the step's candidate
bindings and the plan is scored under its best one (most executable steps, then the goal).

*Within reach* uses the real geometry: an instance is reachable when it lies within
``reach_radius`` (AI2-THOR's interaction distance, 1.5 m) of the receptacle's standing pose or
of the receptacle itself, or of the object the agent walked to. A fixture the layout gives no
position (StoveBurner, GarbageCan in some scenes, the lamps) cannot be refuted and counts as
reachable, except for the look-at goal, which needs the agent at the lamp itself; an object
the plan placed is wherever its receptacle is. Which receptacle an object *starts* in is not
in the data (only its position is), and a receptacle's position is a single point (a 3 m
countertop is one id), so the distance test wrongly rejects some expert pickups (README). The
default ``reach: anywhere`` therefore lets objects be picked up or sliced from wherever the
agent stands, while receptacles and appliances (PutObject, OpenObject, ToggleObject, Heat /
Cool / Clean) still need the agent at them or within reach; ``reach: nearby`` applies the
test to objects too. For the same reason, an object counts as *in* a receptacle only once the
plan put it there: a goal that the initial layout already half-satisfies (a spoon already in
the cup) needs that step done.

ALFRED's high-level Pickup / Put / Heat / Cool expand to low-level actions that open and close
the receptacle themselves, so its expert plans never open anything. ``implicit_open: true``
(default) keeps that semantics; ``false`` is ALFWorld's: a closed receptacle must be opened
with OpenObject first. Slicing leaves the object in place; picking a sliced object up takes
one slice, a new instance of the same type that counts as sliced.
"""

from __future__ import annotations

import copy
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

from gala_core.benchmarks.alfred.scene import (
    CAN_CONTAIN,
    CLEANABLE,
    COOLABLE,
    HEATABLE,
    KNIVES,
    OPENABLE,
    RECEPTACLES,
    SLICEABLE,
    TOGGLEABLE,
    Thing,
    scene_things,
    type_key,
)
from gala_core.errors import ConfigError

# action -> number of arguments
ARITY = {"GotoLocation": 1, "PickupObject": 1, "PutObject": 2, "OpenObject": 1,
         "CloseObject": 1, "ToggleObject": 1, "SliceObject": 1, "CleanObject": 1,
         "HeatObject": 1, "CoolObject": 1}
_ACTION_KEYS = {type_key(a): a for a in ARITY}
_NO_OPS = {"noop", "end"}
_STEP_RE = re.compile(r"^\s*([A-Za-z_][\w ]*?)\s*\((.*)\)\s*\.?\s*$")
# The appliance CleanObject / HeatObject / CoolObject run in, and the state each sets.
APPLIANCE = {"CleanObject": ("SinkBasin", "clean", CLEANABLE),
             "HeatObject": ("Microwave", "hot", HEATABLE),
             "CoolObject": ("Fridge", "cool", COOLABLE)}
TASK_TYPES = ("pick_and_place_simple", "look_at_obj_in_light", "pick_clean_then_place_in_recep",
              "pick_heat_then_place_in_recep", "pick_cool_then_place_in_recep",
              "pick_two_obj_and_place", "pick_and_place_with_movable_recep")


@dataclass(frozen=True, kw_only=True)
class AlfredConfig:
    reach: str        # objects: anywhere | nearby (within reach_radius)
    reach_radius: float      # metres; AI2-THOR's interaction (visibility) distance
    implicit_open: bool     # high-level actions open / close receptacles themselves
    check_affordances: bool  # sliceable / heatable / ... and single-purpose receptacles

    @classmethod
    def from_dict(cls, cfg: dict | None) -> AlfredConfig:
        from gala_core.config import params_from

        out = params_from(cls, cfg, "benchmarks.alfred.executor")
        if out.reach not in ("nearby", "anywhere"):
            raise ConfigError(f"benchmarks.alfred.executor.reach must be nearby or anywhere, got "
                              f"{out.reach!r}", path="params.yaml")
        if not out.reach_radius > 0:
            raise ConfigError(f"benchmarks.alfred.executor.reach_radius must be > 0, got "
                              f"{out.reach_radius!r}", path="params.yaml")
        return out


def parse_step(step: str) -> tuple[str | None, list[str], str | None]:
    """(action, argument type keys, problem) of ``Action(arg, arg)``."""
    m = _STEP_RE.match(step)
    if not m:
        return None, [], f"not an action call: {step!r}"
    action = _ACTION_KEYS.get(type_key(m.group(1)))
    args = [type_key(a) for a in m.group(2).split(",") if a.strip()]
    if action is None:
        if type_key(m.group(1)) in _NO_OPS:
            return "NoOp", args, None
        return None, args, f"unknown action {m.group(1).strip()!r}"
    if action in APPLIANCE and not args:
        return action, args, None  # acts on what is in hand; ALFRED's plans sometimes omit it
    if len(args) != ARITY[action]:
        return action, args, (f"{action} takes {ARITY[action]} argument"
                               f"{'s' if ARITY[action] > 1 else ''}, got {len(args)}")
    return action, args, None


# --------------------------------------------------------------------------------- the state


@dataclass
class AlfredState:
    things: dict[str, Thing]
    by_key: dict[str, list[str]]
    start: tuple[float, float] | None
    on_types: set[str]
    location: list[str] = field(default_factory=list)  # candidate instances; [] = start pose
    location_key: str | None = None
    holding: str | None = None
    container: dict[str, str] = field(default_factory=dict)  # placed object -> receptacle
    opened: set[str] = field(default_factory=set)
    toggled: dict[str, bool] = field(default_factory=dict)  # instance -> on, once toggled
    sliced: set[str] = field(default_factory=set)
    hot: set[str] = field(default_factory=set)
    cool: set[str] = field(default_factory=set)
    clean: set[str] = field(default_factory=set)
    slice_of: dict[str, str] = field(default_factory=dict)
    moved: set[str] = field(default_factory=set)
    choice: int = 0      # which of the step's candidate bindings to take (beam search)
    n_choices: int = 1   # how many the last step had

    def clone(self) -> AlfredState:
        twin = copy.copy(self)
        twin.things = dict(self.things)
        twin.by_key = {k: list(v) for k, v in self.by_key.items()}
        for name in ("location", "container", "opened", "toggled", "sliced", "hot", "cool",
                     "clean", "slice_of", "moved"):
            setattr(twin, name, copy.copy(getattr(self, name)))
        return twin

    def take(self, options: list):
        """The option this branch binds (``choice``), recording how many there were."""
        self.n_choices = len(options)
        return options[min(self.choice, len(options) - 1)]

    @classmethod
    def initial(cls, meta: dict) -> AlfredState:
        things = {t.id: t for t in scene_things(meta)}
        by_key: dict[str, list[str]] = {}
        for t in things.values():
            by_key.setdefault(t.key, []).append(t.id)
        for ids in by_key.values():
            ids.sort()
        init = meta.get("init_action") or {}
        start = (float(init["x"]), float(init["z"])) if "x" in init and "z" in init else None
        on_types = {str(d.get("objectType")) for d in meta.get("object_toggles", [])
                    if isinstance(d, dict) and d.get("isOn")}
        return cls(things, by_key, start, on_types)

    def add(self, thing: Thing) -> None:
        self.things[thing.id] = thing
        self.by_key.setdefault(thing.key, []).append(thing.id)

    # ---------------------------------------------------------------- where things are

    def position(self, oid: str) -> tuple[float, float, float] | None | str:
        """THOR position of an instance now; ``'held'`` when in hand (or inside what is)."""
        seen = set()
        while oid in self.container:
            if oid in seen:  # defensive: a cycle cannot be built by the actions
                break
            seen.add(oid)
            oid = self.container[oid]
        if oid == self.holding:
            return "held"
        return self.things[oid].pos

    def is_on(self, oid: str) -> bool:
        if oid in self.toggled:
            return self.toggled[oid]
        return self.things[oid].type in self.on_types

    def in_hand(self, oid: str) -> bool:
        return self.position(oid) == "held"

    def reachable(self, oid: str, loc: str | None, cfg: AlfredConfig,
                  unrefuted: bool = True) -> bool:
        """Can the agent standing at ``loc`` (None: start pose) touch instance ``oid``?

        A fixture without a position cannot be refuted and counts as reachable unless
        ``unrefuted`` is false (the look-at goal asks for the agent at the lamp itself).
        """
        if self.in_hand(oid):
            return False
        if loc is not None and (loc == oid or self.container.get(oid) == loc):
            return True
        if cfg.reach == "anywhere" and self.things[oid].kind == "object":
            return True
        pos = self.position(oid)
        if pos is None and self.things[oid].kind == "fixture" and oid not in self.container:
            return unrefuted
        r = cfg.reach_radius
        if loc is None:
            if self.start is None:
                return True
            return pos is not None and math.hypot(pos[0] - self.start[0],
                                                  pos[2] - self.start[1]) <= r
        here = self.things[loc]
        here_pos = self.position(loc)
        if here_pos == "held":  # the agent walked to what it then took: it stands there still
            here_pos = here.pos
        if here_pos is None and here.stand is None:
            return True  # a fixture the layout gives no position: cannot refute
        if pos is None:
            return False
        if here.stand is not None and math.hypot(pos[0] - here.stand[0],
                                                 pos[2] - here.stand[1]) <= r:
            return True
        return isinstance(here_pos, tuple) and math.dist(pos, here_pos) <= r

    def locations(self) -> list[str | None]:
        return list(self.location) if self.location else [None]

    def closed_here(self, rid: str, cfg: AlfredConfig) -> bool:
        return (not cfg.implicit_open and self.things[rid].type in OPENABLE
                and rid not in self.opened)

    def kind_of(self, key: str) -> set[str]:
        return {self.things[i].type for i in self.by_key.get(key, [])}


# ------------------------------------------------------------------------------ the actions


@dataclass
class StepResult:
    ok: bool
    reason: str | None = None
    grounding: dict[str, str] = field(default_factory=dict)


def _fail(reason: str) -> StepResult:
    return StepResult(False, reason)


def _narrow(state: AlfredState, loc: str | None) -> None:
    if loc is not None and loc in state.location:
        state.location = [loc]


def _pick_candidates(state: AlfredState, key: str, cfg: AlfredConfig, slicing: bool = False
                     ) -> list[tuple[int, float, str, str | None]]:
    """Instances of ``key`` the agent could take now, best first: (rank, distance, id, loc)."""
    out = []
    for oid in state.by_key.get(key, []):
        thing = state.things[oid]
        if thing.kind != "object" or state.in_hand(oid):
            continue
        holder = state.container.get(oid)
        if holder is not None and state.closed_here(holder, cfg):
            continue
        # where the agent stands: the candidate location nearest the object (itself, when the
        # agent walked to that very object)
        reach = [loc for loc in state.locations() if state.reachable(oid, loc, cfg)]
        for loc in sorted(reach, key=lambda lc: (lc != oid, _distance(state, oid, lc)))[:1]:
            # After SliceObject(apple), "apple" names the slices; otherwise an object the plan
            # has not moved yet before one it already placed (pick-two: the second instance).
            # Slicing: what the plan just placed (an apple put in a pan to be sliced) first.
            if slicing:
                rank = 1 - int(oid in state.moved)
            else:
                rank = 0 if oid in state.sliced and oid not in state.slice_of else \
                    1 + int(oid in state.moved)
            out.append((rank, _distance(state, oid, loc), oid, loc))
            break
    out.sort(key=lambda c: (c[0], c[1], c[2]))
    return out


def _distance(state: AlfredState, oid: str, loc: str | None) -> float:
    pos = state.position(oid)
    ref = state.position(loc) if loc is not None else None
    if isinstance(pos, tuple) and isinstance(ref, tuple):
        return math.dist(pos, ref)
    return 0.0


def _unknown(state: AlfredState, key: str, what: str) -> StepResult | None:
    if key not in state.by_key:
        return _fail(f"unknown {what} {key!r}: no such object in this scene")
    return None


def step_goto(state: AlfredState, args: list[str], cfg: AlfredConfig) -> StepResult:
    (key,) = args
    if bad := _unknown(state, key, "location"):
        return bad
    targets = [i for i in state.by_key[key] if not state.in_hand(i)]
    if not targets:
        return _fail(f"the only {key} is in the agent's hand")
    state.location, state.location_key = targets, key
    return StepResult(True, grounding={"location": key})


def step_pickup(state: AlfredState, args: list[str], cfg: AlfredConfig) -> StepResult:
    (key,) = args
    if bad := _unknown(state, key, "object"):
        return bad
    if not any(state.things[i].kind == "object" for i in state.by_key[key]):
        return _fail(f"{key} cannot be picked up")
    if state.holding is not None:
        return _fail(f"hand full: holding {state.things[state.holding].key}")
    for loc in state.locations():
        if loc is not None and state.closed_here(loc, cfg):
            return _fail(f"{state.things[loc].key} is closed: open it first")
    candidates = _pick_candidates(state, key, cfg)
    if not candidates:
        where = state.location_key or "the start position"
        return _fail(f"no {key} within reach of {where}")
    _, _, oid, loc = state.take(candidates)
    _narrow(state, loc)
    if oid in state.sliced:  # take one slice; the sliced object stays where it is
        n = sum(1 for p in state.slice_of.values() if p == oid) + 1
        thing = state.things[oid]
        slice_id = f"{oid}|{thing.type}Sliced_{n}"
        state.add(Thing(slice_id, thing.type, "object", thing.pos))
        state.slice_of[slice_id] = oid
        state.sliced.add(slice_id)
        state.container.pop(slice_id, None)
        oid = slice_id
    state.container.pop(oid, None)
    state.holding = oid
    state.moved.add(oid)
    return StepResult(True, grounding={"object": oid})


def step_put(state: AlfredState, args: list[str], cfg: AlfredConfig) -> StepResult:
    obj_key, rec_key = args
    if bad := _unknown(state, obj_key, "object") or _unknown(state, rec_key, "receptacle"):
        return bad
    if state.holding is None:
        return _fail(f"not holding anything to put (wanted {obj_key})")
    held = state.things[state.holding]
    if held.key != obj_key:
        return _fail(f"holding {held.key}, not {obj_key}")
    if not state.kind_of(rec_key) & RECEPTACLES:
        return _fail(f"{rec_key} is not a receptacle")
    options = [rid for rid in _within_reach(state, rec_key, cfg) if rid != state.holding
               and state.things[rid].type in RECEPTACLES]
    if not options:
        return _fail(f"no {rec_key} here (agent at {state.location_key or 'the start'})")
    rid = state.take(options)
    if state.closed_here(rid, cfg):
        return _fail(f"{rec_key} is closed: open it first")
    allowed = CAN_CONTAIN.get(state.things[rid].type)
    if cfg.check_affordances and allowed is not None and held.type not in allowed:
        return _fail(f"{rec_key} cannot hold {obj_key}")
    _narrow(state, rid)
    state.container[state.holding] = rid
    state.holding = None
    return StepResult(True, grounding={"object": held.id, "receptacle": rid})


def _within_reach(state: AlfredState, key: str, cfg: AlfredConfig) -> list[str]:
    """Instances of ``key`` the agent can act on: where it stands first, then within reach."""
    here = list(state.location) if state.location_key == key else []
    return here + [i for i in state.by_key.get(key, []) if i not in here
                   and any(state.reachable(i, loc, cfg) for loc in state.locations())]


def step_open_close(state: AlfredState, args: list[str], cfg: AlfredConfig, opening: bool
                    ) -> StepResult:
    (key,) = args
    if bad := _unknown(state, key, "receptacle"):
        return bad
    if not state.kind_of(key) & OPENABLE:
        return _fail(f"{key} cannot be opened or closed")
    here = [i for i in _within_reach(state, key, cfg) if state.things[i].type in OPENABLE]
    if not here:
        return _fail(f"no {key} here (agent at {state.location_key or 'the start'})")
    wanted = [i for i in here if (i in state.opened) != opening]
    if not wanted:
        return _fail(f"{key} is already {'open' if opening else 'closed'}")
    rid = state.take(wanted)
    _narrow(state, rid)
    (state.opened.add if opening else state.opened.discard)(rid)
    return StepResult(True, grounding={"receptacle": rid})


def step_toggle(state: AlfredState, args: list[str], cfg: AlfredConfig) -> StepResult:
    (key,) = args
    if bad := _unknown(state, key, "object"):
        return bad
    if cfg.check_affordances and not state.kind_of(key) & TOGGLEABLE:
        return _fail(f"{key} cannot be toggled")
    here = _within_reach(state, key, cfg)
    if not here:
        return _fail(f"no {key} within reach of {state.location_key or 'the start'}")
    oid = state.take(here)
    _narrow(state, oid)
    state.toggled[oid] = not state.is_on(oid)
    return StepResult(True, grounding={"object": oid, "on": str(state.toggled[oid]).lower()})


def step_slice(state: AlfredState, args: list[str], cfg: AlfredConfig) -> StepResult:
    (key,) = args
    if bad := _unknown(state, key, "object"):
        return bad
    if cfg.check_affordances and not state.kind_of(key) & SLICEABLE:
        return _fail(f"{key} cannot be sliced")
    if state.holding is None or state.things[state.holding].type not in KNIVES:
        return _fail("slicing needs a knife or butter knife in hand")
    candidates = [c for c in _pick_candidates(state, key, cfg, slicing=True)
                  if c[2] not in state.sliced]
    if not candidates:
        return _fail(f"no unsliced {key} within reach of {state.location_key or 'the start'}")
    _, _, oid, loc = state.take(candidates)
    _narrow(state, loc)
    state.sliced.add(oid)
    return StepResult(True, grounding={"object": oid})


def step_appliance(state: AlfredState, action: str, args: list[str], cfg: AlfredConfig
                   ) -> StepResult:
    appliance, effect, able = APPLIANCE[action]
    key = args[0] if args else (state.things[state.holding].key if state.holding else "object")
    if bad := _unknown(state, key, "object") if args else None:
        return bad
    if state.holding is None or state.things[state.holding].key != key:
        held = state.things[state.holding].key if state.holding else "nothing"
        return _fail(f"{action} needs the {key} in hand (holding {held})")
    if cfg.check_affordances and state.things[state.holding].type not in able:
        return _fail(f"{key} cannot be {'cleaned' if effect == 'clean' else 'heated' if effect == 'hot' else 'cooled'}")
    if state.location_key != type_key(appliance):
        return _fail(f"{action} needs the agent at a {type_key(appliance)} (agent at "
                     f"{state.location_key or 'the start'})")
    oid = state.holding
    if effect == "hot":
        state.hot.add(oid)
        state.cool.discard(oid)
    elif effect == "cool":
        state.cool.add(oid)
        state.hot.discard(oid)
    else:
        state.clean.add(oid)
    return StepResult(True, grounding={"object": oid, "appliance": state.location[0]})


def execute_step(state: AlfredState, action: str, args: list[str], cfg: AlfredConfig
                 ) -> StepResult:
    if action == "GotoLocation":
        return step_goto(state, args, cfg)
    if action == "PickupObject":
        return step_pickup(state, args, cfg)
    if action == "PutObject":
        return step_put(state, args, cfg)
    if action in ("OpenObject", "CloseObject"):
        return step_open_close(state, args, cfg, action == "OpenObject")
    if action == "ToggleObject":
        return step_toggle(state, args, cfg)
    if action == "SliceObject":
        return step_slice(state, args, cfg)
    return step_appliance(state, action, args, cfg)


# ----------------------------------------------------------------------------------- goals


def _goal_objects(state: AlfredState, target: str, sliced: bool) -> list[str]:
    key = type_key(target)
    # A sliced object stands for its remaining slices (slicing an apple in a pan leaves the
    # slices in the pan).
    return [i for i in state.by_key.get(key, [])
            if state.things[i].kind == "object" and (not sliced or i in state.sliced)]


def _inside(state: AlfredState, oid: str, rec_key: str) -> str | None:
    rid = state.container.get(oid)
    return rid if rid is not None and state.things[rid].key == rec_key else None


def goal_conditions(task_type: str, params: dict, state: AlfredState, cfg: AlfredConfig
                    ) -> list[tuple[str, bool]]:
    """The task type's goal over ``pddl_params`` as named conditions, for the instance (or pair)
    that satisfies most of them; the goal holds when all are true."""
    target = str(params.get("object_target", ""))
    parent = type_key(str(params.get("parent_target", "")))
    mrecep = type_key(str(params.get("mrecep_target", "")))
    toggle = type_key(str(params.get("toggle_target", "")))
    sliced = bool(params.get("object_sliced"))
    name = type_key(target) + (" (sliced)" if sliced else "")
    objs = _goal_objects(state, target, sliced)
    candidates: list[list[tuple[str, bool]]] = []
    if task_type == "look_at_obj_in_light":
        lamps_on = [i for i in state.by_key.get(toggle, []) if state.is_on(i)]
        at_lamp = any(state.location_key == toggle and i in state.location
                      or any(state.reachable(i, loc, cfg, unrefuted=False)
                             for loc in state.locations()) for i in lamps_on)
        holds = state.holding is not None and state.holding in objs
        return [(f"holding a {name}", holds), (f"a {toggle} is on", bool(lamps_on)),
                (f"agent at the lit {toggle}", at_lamp)]
    if task_type == "pick_two_obj_and_place":
        per_recep: dict[str, int] = {}
        for o in objs:
            rid = _inside(state, o, parent)
            if rid:
                per_recep[rid] = per_recep.get(rid, 0) + 1
        best = max(per_recep.values(), default=0)
        return [(f"a first {name} in a {parent}", best >= 1),
                (f"a second {name} in the same {parent}", best >= 2)]
    if task_type == "pick_and_place_with_movable_recep":
        for o in objs or [None]:
            holder = state.container.get(o) if o else None
            in_m = holder is not None and state.things[holder].key == mrecep
            m_in_p = in_m and _inside(state, holder, parent) is not None
            candidates.append([(f"{name} in a {mrecep}", in_m),
                               (f"that {mrecep} in a {parent}", m_in_p)])
    else:
        state_of = {"pick_clean_then_place_in_recep": ("clean", state.clean),
                    "pick_heat_then_place_in_recep": ("hot", state.hot),
                    "pick_cool_then_place_in_recep": ("cool", state.cool)}.get(task_type)
        if task_type not in TASK_TYPES:
            return [(f"known task type ({task_type})", False)]
        for o in objs or [None]:
            conds = []
            if state_of:
                conds.append((f"{name} is {state_of[0]}", o is not None and o in state_of[1]))
            conds.append((f"{name} in a {parent}",
                          o is not None and _inside(state, o, parent) is not None
                          and not state.in_hand(o)))
            candidates.append(conds)
    return max(candidates, key=lambda c: (all(v for _, v in c), sum(v for _, v in c)))


# --------------------------------------------------------------------------------- scoring


@dataclass
class AlfredResult:
    executable: list[bool]
    trace: list[dict]
    goal: list[tuple[str, bool]]

    @property
    def goal_satisfied(self) -> bool:
        return bool(self.goal) and all(v for _, v in self.goal)

    @property
    def first_failure(self) -> tuple[int, str] | None:
        for t in self.trace:
            if not t["ok"]:
                return t["step"], t["reason"]
        return None


def _run_key(run: tuple[AlfredState, list[bool], list[dict]], meta: dict, cfg: AlfredConfig
             ) -> tuple:
    goal = goal_conditions(meta.get("task_type", ""), meta.get("pddl_params") or {}, run[0], cfg)
    return (sum(run[1]), all(v for _, v in goal), sum(v for _, v in goal))


def execute_plan(meta: dict, plan: list[str], cfg: AlfredConfig,
                 beam: int = 24, branch: int = 6) -> AlfredResult:
    """Run ``plan`` (``Action(arg, ...)`` steps) from the trial's initial scene.

    A type-level step can bind several instances (which of three countertops, which tomato).
    The plan is scored under its best binding: a beam search keeps the ``beam`` best partial
    runs (most executable steps so far), trying up to ``branch`` bindings per step; the run with
    the most executable steps, then the goal, then goal progress, is reported.
    """
    runs: list[tuple[AlfredState, list[bool], list[dict]]] = [(AlfredState.initial(meta), [], [])]
    for text in plan:
        action, args, problem = parse_step(text)
        if action == "NoOp" and problem is None:
            continue  # the expert plans' end marker; dropped as in the gold plans
        successors = []
        for state, executable, trace in runs:
            k = len(trace)
            choice, n = 0, 1
            while choice < min(n, branch):
                twin = state.clone()
                twin.choice, twin.n_choices = choice, 1
                result = _fail(problem) if problem is not None else \
                    execute_step(twin, action, args, cfg)
                n = twin.n_choices if result.ok else 1
                if not result.ok:
                    twin = state  # a failed step leaves the state unchanged
                entry = {"step": k, "text": text, "action": action, "args": args,
                         "ok": result.ok, "reason": result.reason,
                         "grounding": result.grounding}
                successors.append((twin, executable + [result.ok], trace + [entry]))
                choice += 1
                if not result.ok:
                    break
        # stable sort: among equals the earlier (first-choice) binding wins, deterministically
        successors.sort(key=lambda r: -sum(r[1]))
        runs = successors[:beam]
    state, executable, trace = max(runs, key=lambda r: _run_key(r, meta, cfg))
    goal = goal_conditions(meta.get("task_type", ""), meta.get("pddl_params") or {}, state, cfg)
    return AlfredResult(executable, trace, goal)


def score_sample(sample: dict, plan: list[str] | None, executor_cfg: dict[str, Any]) -> dict:
    """The EVAL_SAMPLES fields of one ALFRED sample (``excluded`` set when it cannot be scored).

    ``executor_cfg`` is ``benchmarks.alfred.executor``. The task type's goal check is ALFRED's
    own success criterion, so it is both ``goal`` and ``corr``.
    """
    alfred_cfg = AlfredConfig.from_dict(executor_cfg)
    meta_text = sample.get("meta_json")
    if not meta_text or sample.get("problems"):
        return {"excluded": "; ".join(sample.get("problems") or []) or "unreadable trajectory"}
    if plan is None:
        return {"excluded": "no plan for this sample"}
    result = execute_plan(json.loads(meta_text), plan, alfred_cfg)
    first = result.first_failure
    n = len(result.executable)
    unsatisfied = [name for name, ok in result.goal if not ok]
    return {
        "n_steps": n,
        "exec": sum(result.executable) / n if n else 0.0,
        "corr": float(result.goal_satisfied),
        "goal": float(result.goal_satisfied),
        "first_failure_step": first[0] if first else None,
        "first_failure_reason": first[1] if first else ("empty plan" if not n else None),
        "unknown_verbs": sorted({t["text"].split("(")[0].strip() for t in result.trace
                                 if t["action"] is None}),
        "unsatisfied": unsatisfied,
        "goal_progress": round(sum(ok for _, ok in result.goal) / max(1, len(result.goal)), 6),
        "trace": json.dumps(result.trace, sort_keys=True),
    }


# ------------------------------------------------------------------------------- reporting


def cell(rows: list[dict]) -> dict:
    scored = [r for r in rows if r["excluded"] is None]

    def mean(key: str) -> float | None:
        vals = [r[key] for r in scored if r[key] is not None]
        return round(sum(vals) / len(vals), 6) if vals else None

    return {"exec": mean("exec"), "lcs": mean("lcs"), "corr": mean("corr"), "n": len(scored)}


def gold_failures(samples: list[dict], rows: list[dict]) -> tuple[str, dict]:
    """Every ALFRED gold plan that fails a step or its goal, with the first failure and the
    unmet goal conditions (markdown), and counts per split."""
    by_id = {s["sample_id"]: s for s in samples}
    failing = [r for r in rows if r["sample_id"] in by_id and r["excluded"] is None
               and (r["exec"] < 1 or r["corr"] < 1)]
    counts: dict[str, Any] = {}
    for split in sorted({r["split"] for r in rows if r["sample_id"] in by_id}):
        scored = [r for r in rows if r["split"] == split and r["excluded"] is None
                  and r["sample_id"] in by_id]
        counts[split] = {"plans": len(scored),
                         "exec_below_1": sum(1 for r in scored if r["exec"] < 1),
                         "goal_failed": sum(1 for r in scored if r["corr"] < 1),
                         "exec": cell(scored)["exec"], "goal": cell(scored)["corr"]}
    lines = ["| sample | exec | goal | first failing step | unmet goal conditions |",
             "|---|---:|---:|---|---|"]
    for r in failing:
        trace = json.loads(r["trace"])
        step = next((t["text"] for t in trace if not t["ok"]), "")
        reason = f"`{step}`: {r['first_failure_reason']}" if step else "–"
        lines.append(f"| {r['sample_id']} | {r['exec']:.2f} | {r['corr']:.0f} | {reason} | "
                     f"{'; '.join(r['unsatisfied']) or '–'} |")
    return "\n".join(lines) + "\n", counts
