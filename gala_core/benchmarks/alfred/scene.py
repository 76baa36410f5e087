"""The AI2-THOR scene of an ALFRED trial: every instance with its real position and affordances.

One model of the scene serves two steps: detect (Step 1's nodes x_i = position, label,
attributes) and the symbolic executor of :mod:`gala_core.benchmarks.alfred.executor`. It is built from
the trial's ``meta_json`` only (scene poses, toggles and layout files), never from the gold
plan, whose ``planner_action`` ids would leak the answer.

- **Movable objects**: ``scene.object_poses``, one instance per pose, with THOR's object id
  ``Type|+x.xx|+y.yy|+z.zz`` rebuilt from the position.
- **Receptacles**: the layout's receptacle ids (``Cabinet|+00.68|+00.50|-02.20``; the position
  is encoded in the id) with the agent's standing pose in front of each.
- **Fixtures without a position**: types the scene lists (``FloorPlan<N>-objects.json``) but
  neither poses nor the layout place (StoveBurner, CoffeeMachine, DeskLamp, ...). They exist
  for the executor; they are not nodes of the geometric hypergraph.

Coordinates are AI2-THOR's, in metres, y up. Object rows put the floor plane in ``x``/``y``
(THOR x, z) and the height in ``z`` (THOR y), so that ``x``/``y`` mean the same plane as the
2-D layouts and detector boxes of the other backends.

Affordance tables follow ALFRED's own action-object lists (``gen/constants.py``:
VAL_ACTION_OBJECTS, OPENABLE_CLASS_LIST, MOVABLE_RECEPTACLES, RECEPTACLES).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

OPENABLE = frozenset({"Fridge", "Cabinet", "Microwave", "Drawer", "Safe", "Box"})
TOGGLEABLE = frozenset({"DeskLamp", "FloorLamp", "Microwave", "Toaster", "CoffeeMachine",
                        "Faucet", "StoveKnob", "LightSwitch", "Television", "Laptop"})
SLICEABLE = frozenset({"Apple", "Bread", "Lettuce", "Potato", "Tomato"})
KNIVES = frozenset({"Knife", "ButterKnife"})
HEATABLE = frozenset({"Apple", "Bread", "Cup", "Egg", "Mug", "Plate", "Potato", "Tomato"})
COOLABLE = frozenset({"Apple", "Bowl", "Bread", "Cup", "Egg", "Lettuce", "Mug", "Pan", "Plate",
                      "Pot", "Potato", "Tomato", "WineBottle"})
CLEANABLE = frozenset({"Apple", "Bowl", "ButterKnife", "Cloth", "Cup", "DishSponge", "Egg",
                       "Fork", "Kettle", "Knife", "Ladle", "Lettuce", "Mug", "Pan", "Plate",
                       "Pot", "Potato", "SoapBar", "Spatula", "Spoon", "Tomato"})
MOVABLE_RECEPTACLES = frozenset({"Bowl", "Box", "Cup", "Mug", "Plate", "Pan", "Pot"})
RECEPTACLES = frozenset({"ArmChair", "BathtubBasin", "Bed", "Cabinet", "Cart", "CoffeeMachine",
                         "CoffeeTable", "CounterTop", "Desk", "DiningTable", "Drawer", "Dresser",
                         "Fridge", "GarbageCan", "HandTowelHolder", "LaundryHamper",
                         "Microwave", "Ottoman", "PaintingHanger", "Safe", "Shelf", "SideTable",
                         "SinkBasin", "Sofa", "StoveBurner", "TVStand", "Toaster", "Toilet",
                         "ToiletPaperHanger", "TowelHolder"}) | MOVABLE_RECEPTACLES
# Single-purpose receptacles: what ALFRED lets them hold (the rest hold any pickupable).
CAN_CONTAIN = {"CoffeeMachine": frozenset({"Mug", "Cup"}),
               "ToiletPaperHanger": frozenset({"ToiletPaper"}),
               "HandTowelHolder": frozenset({"HandTowel"}),
               "TowelHolder": frozenset({"Towel"}),
               "StoveBurner": frozenset({"Pan", "Pot", "Kettle"})}
# THOR states that ``dirty_and_empty`` initialises.
DIRTYABLE = frozenset({"Bowl", "Cloth", "Cup", "Mug", "Pan", "Plate", "Pot"})
FILLABLE = frozenset({"Bowl", "Cup", "Kettle", "Mug", "Pot", "WateringCan", "WineBottle"})


@dataclass(frozen=True)
class Thing:
    """One instance of the scene. ``pos`` = THOR (x, y, z) or None; ``stand`` = (x, z) where
    the agent stands to use a receptacle (None for objects and fixtures)."""

    id: str
    type: str
    kind: str  # object | receptacle | fixture
    pos: tuple[float, float, float] | None
    stand: tuple[float, float] | None = None

    @property
    def key(self) -> str:
        return type_key(self.type)


def type_key(name: str) -> str:
    """Plan arguments name types loosely (``alarmclock``, ``Alarm Clock``): compare this."""
    return re.sub(r"[^a-z0-9]", "", name.lower())


def thor_coord(value: float) -> str:
    """THOR's id formatting of one coordinate (C# ``+00.00;-00.00;00.00``)."""
    text = f"{abs(value):05.2f}"
    if text == "00.00":
        return text
    return ("-" if value < 0 else "+") + text


def thor_id(type_: str, x: float, y: float, z: float) -> str:
    return f"{type_}|{thor_coord(x)}|{thor_coord(y)}|{thor_coord(z)}"


def receptacle_type(object_id: str) -> str:
    """``Sink|...|SinkBasin`` -> SinkBasin; ``Cabinet|+00.68|...`` -> Cabinet."""
    parts = object_id.split("|")
    return parts[-1] if len(parts) > 4 else parts[0]


def readable(type_: str) -> str:
    """``AlarmClock`` -> ``alarm clock``; ``TVStand`` -> ``tv stand``."""
    return re.sub(r"(?<=[a-z])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", " ", type_).lower()


def scene_things(meta: dict) -> list[Thing]:
    """Every instance of the trial's scene: objects (poses), receptacles (layout), fixtures."""
    things: list[Thing] = []
    seen: set[str] = set()
    for pose in meta.get("object_poses", []):
        type_ = str(pose["name"]).split("_")[0]
        oid = thor_id(type_, pose["x"], pose["y"], pose["z"])
        if oid in seen:  # the same object posed twice at one spot: one instance
            continue
        seen.add(oid)
        things.append(Thing(oid, type_, "object", (float(pose["x"]), float(pose["y"]),
                                                   float(pose["z"]))))
    for rid, stand in sorted((meta.get("receptacles") or {}).items()):
        parts = rid.split("|")
        try:
            pos = (float(parts[1]), float(parts[2]), float(parts[3]))
        except (IndexError, ValueError):
            pos = None
        stand_xz = (float(stand[0]), float(stand[1])) if stand and len(stand) >= 2 else None
        things.append(Thing(rid, receptacle_type(rid), "receptacle", pos, stand_xz))
    placed = {t.type for t in things}
    for type_ in sorted(set(meta.get("scene_types") or []) - placed):
        things.append(Thing(type_, type_, "fixture", None))
    return things


def initial_states(thing: Thing, meta: dict) -> list[str]:
    """State attributes at the start: affordances, open/closed, on/off, dirty/empty."""
    t = thing.type
    states = []
    if thing.kind == "object":
        states.append("pickupable")
    if t in RECEPTACLES:
        states.append("receptacle")
    for name, table in (("openable", OPENABLE), ("toggleable", TOGGLEABLE),
                        ("sliceable", SLICEABLE), ("heatable", HEATABLE),
                        ("coolable", COOLABLE), ("cleanable", CLEANABLE)):
        if t in table:
            states.append(name)
    if t in OPENABLE:
        states.append("closed")  # ALFRED scenes start with every openable closed
    toggles = {str(d.get("objectType")): bool(d.get("isOn")) for d in meta.get("object_toggles", [])
               if isinstance(d, dict)}
    if t in toggles:
        states.append("on" if toggles[t] else "off")
    if meta.get("dirty_and_empty"):
        if t in DIRTYABLE:
            states.append("dirty")
        if t in FILLABLE:
            states.append("empty")
    return states


def object_rows(sample_id: str, meta: dict) -> list[dict]:
    """OBJECTS rows (Step 1 nodes) for every positioned instance of the trial's scene."""
    rows = []
    for thing in scene_things(meta):
        if thing.pos is None:
            continue
        x, height, z = thing.pos
        rows.append({
            "sample_id": sample_id,
            "object_id": thing.id,
            "label": readable(thing.type),
            "category": thing.type,
            "attributes": initial_states(thing, meta),
            "frame": None,
            "bbox": None,
            "x": x,
            "y": z,
            "z": height,
            "score": 1.0,
            "backend": "scene_graph",
        })
    return rows


# counterfactual-score's rule on ALFRED. An ALFRED trial is AI2-THOR's real initial state of
# its scene and the benchmark has no counterfactual variants, so there is no ground truth to fit
# or measure a scorer on: every attribute is normal (r = 0) and nothing is flagged in G_k.
ATTRIBUTE_RULE = "rule"
ATTRIBUTE_RULE_TEXT = ("ALFRED: no counterfactual variants; every attribute is the scene's real "
                       "initial state, r = 0")


def attribute_scores(objects: list[dict]) -> list[dict]:
    """ATTRIBUTE_SCORES rows for ALFRED objects under that rule (one per attribute)."""
    return [{"sample_id": o["sample_id"], "object_id": o["object_id"], "attribute": a,
             "r": 0.0, "backend": ATTRIBUTE_RULE, "problem": None}
            for o in objects for a in o["attributes"]]
