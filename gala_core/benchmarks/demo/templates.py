"""Activity templates: gather things into (or onto) a place, with a twist only the scene shows.

Every template is one schema, *put these items into / onto that destination*, filled with its
own items, source, destination and the places an item may be instead. A template adds the
task's objects to a problem, writes its BDDL ``:goal`` (``forall`` over a kind with several
instances, ground atoms otherwise), the ground *targets* the planner searches for, the tools a
plan may use, and the task description.

The counterfactual variant keeps the household, the objects, the task text and the goal, and
changes one ``:init`` condition that blocks the usual plan. Which one is drawn per pair among
the template's :attr:`Template.twists` (so every kind of twist appears in many templates, and a
planner can learn it in training templates and meet it again in unseen ones):

- ``elsewhere``: one item lies in another room (on a surface there), not at the usual source;
- ``hidden``: one item is inside a closed piece of furniture (``not open``), to be opened first;
- ``closed``: the destination, open in the normal variant, is closed;
- ``frozen``: one food item is frozen and must be thawed before it is put away;
- ``dirty``: one item is stained and must be cleaned (the sponge by the kitchen sink, present
  in both variants) before it is put away.

The task text is the same in both variants: it names the items and the destination, never
where the items are or what state they are in. So a planner that reads only the text writes the
same plan for both variants and fails the counterfactual one, and a planner that reads the scene
(the hypergraph knowledge G_k: each object's relations and states) can see the twist.

Random choices shared by both variants are drawn first, in the same order, so that the two
variants of one pair describe the same household and differ only in the counterfactual.
All text here is the generator's own wording.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from gala_core.benchmarks.demo.scene import ProblemBuilder, g, label, var

NUMBER_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
INSTRUCTION = ("Answer with the plan only: one action(object) step per line, no explanations. "
               "You can use walk_to, grab, place_inside, place_on_top, open, close, clean, "
               "wipe, wash, dust, thaw and switch_on/switch_off.")
TWISTS = ("elsewhere", "hidden", "closed", "frozen", "dirty")
#: where the sponge for ``dirty`` twists lies (every template that allows them has a kitchen sink)
TOOL = ("sponge.n.01", "kitchen", "sink.n.01")

Target = tuple[bool, str, tuple[str, ...]]  # (positive, predicate, args): a ground literal
Place = tuple[str, str, str]  # (room, category, relation): "ontop" / "inside" a piece, "onfloor"


@dataclass
class Task:
    """What a template adds to a problem besides objects and facts."""

    goal: str
    targets: list[Target]
    description: str
    tools: list[str] = field(default_factory=list)
    clean_verb: str = "clean"
    twist: str = ""  # the counterfactual's kind (empty for a normal variant)
    twist_object: str = ""  # the instance the twist is about (the item or the destination)
    twist_text: str = ""  # one readable sentence: what only the scene shows


@dataclass(frozen=True)
class Template:
    """One activity: items from ``source`` to ``destination``, and its admissible twists.

    Args:
        activity: the activity name (the split is by activity).
        kind: the ActPlan-1K kind of activity it resembles.
        items: categories the items are drawn from (``n_kinds`` of them, each 1..``per_kind``).
        source: where the items usually are.
        destination: (room, category, relation) of the place they go; ``dest_on``: when the
            destination is a movable container (toy box, basket), the place it stands.
        elsewhere: a surface in another room, for ``elsewhere``.
        hidden: a closed openable piece, for ``hidden``.
        twists: the twist kinds this template draws from (see the module docstring).
        phrase: the goal phrase, ``{items}`` filled with the listing of the items.
        frozen_ok: categories that may be frozen (food), for ``frozen``.
    """

    activity: str
    kind: str
    items: tuple[str, ...]
    n_kinds: tuple[int, int]
    per_kind: int
    source: Place
    destination: Place
    elsewhere: tuple[str, str]
    hidden: tuple[str, str]
    twists: tuple[str, ...]
    phrase: str
    dest_on: Place | None = None
    frozen_ok: tuple[str, ...] = ()

    @property
    def counterfactual(self) -> str:
        """The twist kinds, joined (the manifest lists them)."""
        return "|".join(self.twists)

    @property
    def rooms(self) -> dict[str, frozenset[str]]:
        """Furniture every household hosting this template must have."""
        need: dict[str, set[str]] = {"kitchen": {TOOL[2]}} if "dirty" in self.twists else {}
        for room, cat, rel in (self.source, self.destination, *(
                [self.dest_on] if self.dest_on else []),
                (*self.elsewhere, "ontop"), (*self.hidden, "inside")):
            need.setdefault(room, set())
            if rel != "onfloor" and not (self.dest_on and (room, cat, rel) == self.destination):
                need[room].add(cat)
        return {room: frozenset(cats) for room, cats in need.items()}

    def build(self, b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
        return build_task(self, b, rng, cf)


def plural(word: str, n: int = 2) -> str:
    if n == 1:
        return word
    if word.endswith(("s", "x", "ch", "sh")):
        return word + "es"
    if word.endswith("f"):
        return word[:-1] + "ves"
    if word.endswith("y") and word[-2:-1] not in "aeiou":
        return word[:-1] + "ies"
    return word + "s"


def count(n: int, category: str) -> str:
    return f"{NUMBER_WORDS.get(n, str(n))} {plural(label(category), n)}"


def article(word: str) -> str:
    return f"{'an' if word[0] in 'aeiou' else 'a'} {word}"


def listing(parts: list[str]) -> str:
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def conj(parts: list[str]) -> str:
    return parts[0] if len(parts) == 1 else "(and " + " ".join(parts) + ")"


def atom(pred: str, *args: str) -> str:
    return f"({pred} {' '.join(args)})"


def describe(goal_text: str) -> str:
    return f"The task goal is to {goal_text}.\n{INSTRUCTION}"


def _place(b: ProblemBuilder, place: Place, open_: bool | None = None) -> tuple[str, str]:
    """(support instance, relation) of a place, creating the piece or floor."""
    room, cat, rel = place
    if rel == "onfloor":
        return b.floor(room), "onfloor"
    return b.piece(room, cat, open_=open_), rel


def build_task(t: Template, b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    """Objects, facts, goal and targets of template ``t``; the twist only when ``cf``."""
    # shared draws first, in a fixed order: both variants of a pair consume the same numbers
    kinds = rng.sample(t.items, k=rng.randint(*t.n_kinds))
    numbers = [rng.randint(1, t.per_kind) for _ in kinds]
    twist = rng.choice(t.twists)
    if twist == "frozen":
        candidates = [k for k in kinds if k in t.frozen_ok] or [k for k in t.items
                                                                if k in t.frozen_ok][:1]
        if candidates[0] not in kinds:
            kinds, numbers = kinds + candidates[:1], numbers + [1]
        twist_kind = rng.choice(candidates)
    else:
        twist_kind = rng.choice(kinds)
    source, source_rel = _place(b, t.source)
    dest_open = None
    if t.dest_on is not None:
        on, on_rel = _place(b, t.dest_on)
        dest = b.item(t.destination[1], on_rel, on)
        if t.destination[2] == "inside" and "closed" in t.twists:
            b.fact("open", dest, positive=not (cf and twist == "closed"))
    else:
        if "closed" in t.twists:
            dest_open = not (cf and twist == "closed")
        dest, _ = _place(b, t.destination, open_=dest_open)
    tools: list[str] = []
    if "dirty" in t.twists:
        tools.append(b.item(TOOL[0], "ontop", b.piece(TOOL[1], TOOL[2])))
    items: dict[str, list[str]] = {}
    twist_object = ""
    for kind, n in zip(kinds, numbers):
        items[kind] = []
        for i in range(n):
            special = cf and kind == twist_kind and i == 0 and twist != "closed"
            states: list[str] = []
            if special and twist == "frozen":
                states.append("frozen")
            if special and twist == "dirty":
                states.append("stained")
            if special and twist == "elsewhere":
                inst = b.item(kind, "ontop", b.piece(*t.elsewhere), *states)
            elif special and twist == "hidden":
                inst = b.item(kind, "inside", b.piece(*t.hidden, open_=False), *states)
            else:
                inst = b.item(kind, source_rel, source, *states)
            if special:
                twist_object = inst
            items[kind].append(inst)
    if twist == "hidden" and not cf:
        b.piece(*t.hidden, open_=False)  # the same furniture in both variants
    if twist == "elsewhere" and not cf:
        b.piece(*t.elsewhere)
    rel = "inside" if t.destination[2] == "inside" else "ontop"
    guard = [p for p, on in (("frozen", "frozen" in t.twists), ("stained", "dirty" in t.twists))
             if on]
    goals, targets = [], []
    for kind, insts in items.items():
        conds = [atom(rel, var(kind), g(dest))] + [f"(not {atom(p, var(kind))})" for p in guard
                                                   if p != "frozen" or kind in t.frozen_ok]
        if len(insts) > 1:
            goals.append(f"(forall ({var(kind)} - {kind}) {conj(conds)})")
        else:
            goals.append(conj(conds).replace(var(kind), g(insts[0])))
        for inst in insts:
            targets.append((True, rel, (inst, dest)))
            if inst == twist_object and twist in ("frozen", "dirty"):
                targets.insert(0, (False, "frozen" if twist == "frozen" else "stained", (inst,)))
    what = listing([count(n, k) if n > 1 else f"the {label(k)}" for k, n in zip(kinds, numbers)])
    task = Task(conj(goals), targets, describe(t.phrase.format(items=what)), tools=tools)
    if cf:
        task.twist, task.twist_object = twist, twist_object or dest
        task.twist_text = twist_sentence(twist, twist_object or dest, t)
    else:
        task.twist = ""
    return task


def twist_sentence(twist: str, inst: str, t: Template) -> str:
    """What only the scene shows, in words (for pictures and the manifest, never the task)."""
    what = label(inst)
    return {
        "elsewhere": f"the {what} is on the {label(t.elsewhere[1])} in the "
                     f"{t.elsewhere[0].replace('_', ' ')}, not with the others",
        "hidden": f"the {what} is inside the closed {label(t.hidden[1])} "
                  f"({t.hidden[0].replace('_', ' ')})",
        "closed": f"the {what} is closed: open it first",
        "frozen": f"the {what} is frozen: thaw it first",
        "dirty": f"the {what} is stained: clean it with the sponge first",
    }[twist]


# ------------------------------------------------------------------------------- templates

GROCERIES = ("apple.n.01", "banana.n.02", "milk.n.01", "yogurt.n.01", "cheese.n.01",
             "egg.n.02", "carrot.n.03", "butter.n.01", "lettuce.n.03")
GIFT_ITEMS = ("cookie.n.01", "candle.n.01", "greeting_card.n.01", "chocolate.n.02")
MEATS = ("chicken.n.01", "steak.n.01", "salmon.n.03", "sausage.n.01")
DISHES = ("plate.n.04", "bowl.n.01", "mug.n.04")
LUNCH = ("sandwich.n.01", "apple.n.01", "yogurt.n.01", "orange_juice.n.01")
TOYS = ("teddy_bear.n.01", "ball.n.01", "doll.n.01", "puzzle.n.02")
CLOTHES = ("shirt.n.01", "sock.n.01", "sweater.n.01", "dress.n.01")
BOOKS = ("book.n.02", "photo_album.n.01")
SUPPLIES = ("towel.n.01", "soap.n.01", "toothbrush.n.01", "shampoo.n.01")

TEMPLATES: tuple[Template, ...] = (
    Template("storing_groceries", "store groceries", GROCERIES, (2, 3), 1,
             ("kitchen", "countertop.n.01", "ontop"),
             ("kitchen", "electric_refrigerator.n.01", "inside"),
             ("dining_room", "table.n.02"), ("kitchen", "cabinet.n.01"),
             ("elsewhere", "hidden", "frozen"), "put {items} away in the refrigerator",
             frozen_ok=GROCERIES),
    Template("filling_gift_baskets", "assemble baskets", GIFT_ITEMS, (2, 3), 1,
             ("living_room", "coffee_table.n.01", "ontop"), ("living_room", "basket.n.01", "inside"),
             ("dining_room", "table.n.02"), ("dining_room", "sideboard.n.01"),
             ("elsewhere", "hidden"), "put {items} into the gift basket",
             dest_on=("living_room", "floor.n.01", "onfloor")),
    Template("preparing_dinner", "thaw food", MEATS, (1, 2), 1,
             ("kitchen", "electric_refrigerator.n.01", "inside"),
             ("kitchen", "countertop.n.01", "ontop"),
             ("dining_room", "table.n.02"), ("kitchen", "cabinet.n.01"),
             ("frozen", "elsewhere", "dirty"),
             "get {items} ready for dinner on the kitchen countertop", frozen_ok=MEATS),
    Template("putting_away_dishes", "put away dishes", DISHES, (1, 2), 2,
             ("dining_room", "table.n.02", "ontop"), ("kitchen", "cabinet.n.01", "inside"),
             ("living_room", "coffee_table.n.01"), ("kitchen", "dishwasher.n.01"),
             ("dirty", "elsewhere", "hidden"), "put {items} away in the kitchen cabinet"),
    Template("setting_the_table", "set the table", DISHES, (2, 2), 2,
             ("kitchen", "cabinet.n.01", "inside"), ("dining_room", "table.n.02", "ontop"),
             ("living_room", "coffee_table.n.01"), ("kitchen", "dishwasher.n.01"),
             ("dirty", "hidden", "elsewhere"), "set the dining table with {items}"),
    Template("packing_lunch", "pack food", LUNCH, (2, 3), 1,
             ("kitchen", "countertop.n.01", "ontop"), ("dining_room", "backpack.n.01", "inside"),
             ("dining_room", "table.n.02"), ("kitchen", "electric_refrigerator.n.01"),
             ("frozen", "closed", "hidden"), "pack {items} into the backpack",
             dest_on=("dining_room", "chair.n.01", "ontop"),
             frozen_ok=("sandwich.n.01", "yogurt.n.01", "orange_juice.n.01")),
    Template("tidying_toys", "tidy up", TOYS, (2, 3), 1,
             ("living_room", "floor.n.01", "onfloor"), ("living_room", "toy_box.n.01", "inside"),
             ("bedroom", "bed.n.01"), ("bedroom", "dresser.n.01"),
             ("closed", "hidden", "elsewhere"), "put {items} into the toy box",
             dest_on=("living_room", "floor.n.01", "onfloor")),
    Template("doing_laundry", "do laundry", CLOTHES, (2, 3), 1,
             ("bedroom", "bed.n.01", "ontop"), ("utility_room", "washer.n.03", "inside"),
             ("living_room", "sofa.n.01"), ("bedroom", "dresser.n.01"),
             ("closed", "hidden", "elsewhere"), "load {items} into the washer"),
    Template("boxing_books", "box up for storage", BOOKS, (1, 2), 3,
             ("living_room", "shelf.n.01", "ontop"), ("living_room", "carton.n.02", "inside"),
             ("bedroom", "shelf.n.01"), ("bedroom", "dresser.n.01"),
             ("closed", "elsewhere", "hidden"), "pack {items} into the carton for storage",
             dest_on=("living_room", "floor.n.01", "onfloor")),
    Template("stocking_the_bathroom", "store supplies", SUPPLIES, (2, 3), 1,
             ("utility_room", "shelf.n.01", "ontop"), ("bathroom", "cabinet.n.01", "inside"),
             ("kitchen", "countertop.n.01"), ("utility_room", "clothes_dryer.n.01"),
             ("elsewhere", "hidden"), "put {items} away in the bathroom cabinet"),
)
BY_ACTIVITY = {t.activity: t for t in TEMPLATES}

SNACKS = ("cookie.n.01", "chocolate.n.02", "apple.n.01", "cheese.n.01")
LEFTOVERS = ("chicken.n.01", "salmon.n.03", "cheese.n.01", "sandwich.n.01")
SCHOOL = ("book.n.02", "pencil_box.n.01", "sandwich.n.01")

#: ten more of the same schema: more kinds of source, destination and hiding place seen in
#: training, so that the planner has to read them rather than remember one template's route
MORE_TEMPLATES: tuple[Template, ...] = (
    Template("clearing_the_table", "clear the table", DISHES, (1, 2), 2,
             ("dining_room", "table.n.02", "ontop"), ("kitchen", "dishwasher.n.01", "inside"),
             ("living_room", "coffee_table.n.01"), ("kitchen", "cabinet.n.01"),
             ("elsewhere", "hidden", "dirty"), "load {items} into the dishwasher"),
    Template("putting_toys_on_the_bed", "tidy up", TOYS, (2, 3), 1,
             ("living_room", "coffee_table.n.01", "ontop"), ("bedroom", "bed.n.01", "ontop"),
             ("dining_room", "table.n.02"), ("bedroom", "dresser.n.01"),
             ("elsewhere", "hidden"), "put {items} on the bed"),
    Template("serving_snacks", "serve food", SNACKS, (2, 3), 1,
             ("kitchen", "cabinet.n.01", "inside"), ("living_room", "coffee_table.n.01", "ontop"),
             ("dining_room", "table.n.02"), ("kitchen", "electric_refrigerator.n.01"),
             ("frozen", "elsewhere", "hidden"), "serve {items} on the coffee table",
             frozen_ok=("chocolate.n.02", "apple.n.01", "cheese.n.01")),
    Template("packing_the_school_bag", "pack a bag", SCHOOL, (2, 3), 1,
             ("bedroom", "shelf.n.01", "ontop"), ("bedroom", "backpack.n.01", "inside"),
             ("living_room", "sofa.n.01"), ("bedroom", "dresser.n.01"),
             ("closed", "elsewhere", "hidden"), "pack {items} into the backpack",
             dest_on=("bedroom", "bed.n.01", "ontop")),
    Template("storing_leftovers", "store food", LEFTOVERS, (2, 3), 1,
             ("dining_room", "table.n.02", "ontop"),
             ("kitchen", "electric_refrigerator.n.01", "inside"),
             ("living_room", "coffee_table.n.01"), ("dining_room", "sideboard.n.01"),
             ("elsewhere", "hidden"), "put {items} away in the refrigerator"),
    Template("putting_away_clothes", "put away clothes", CLOTHES, (2, 3), 1,
             ("bedroom", "bed.n.01", "ontop"), ("bedroom", "dresser.n.01", "inside"),
             ("living_room", "sofa.n.01"), ("utility_room", "clothes_dryer.n.01"),
             ("elsewhere", "hidden"), "put {items} away in the dresser"),
    Template("stocking_the_pantry", "store groceries", GROCERIES, (2, 3), 1,
             ("dining_room", "table.n.02", "ontop"), ("kitchen", "cabinet.n.01", "inside"),
             ("living_room", "coffee_table.n.01"), ("dining_room", "sideboard.n.01"),
             ("elsewhere", "hidden", "frozen"), "put {items} away in the kitchen cabinet",
             frozen_ok=GROCERIES),
    Template("collecting_laundry", "do laundry", CLOTHES, (2, 3), 1,
             ("living_room", "sofa.n.01", "ontop"), ("utility_room", "hamper.n.02", "inside"),
             ("bedroom", "bed.n.01"), ("bedroom", "dresser.n.01"),
             ("closed", "elsewhere", "hidden"), "put {items} into the hamper"),
    Template("shelving_books", "tidy up", BOOKS, (1, 2), 3,
             ("living_room", "coffee_table.n.01", "ontop"), ("living_room", "shelf.n.01", "ontop"),
             ("bedroom", "bed.n.01"), ("bedroom", "dresser.n.01"),
             ("elsewhere", "hidden"), "put {items} back on the shelf"),
    Template("setting_out_bath_supplies", "prepare a bath", SUPPLIES, (2, 3), 1,
             ("bathroom", "cabinet.n.01", "inside"), ("bathroom", "bathtub.n.01", "ontop"),
             ("bedroom", "bed.n.01"), ("utility_room", "clothes_dryer.n.01"),
             ("elsewhere", "hidden", "dirty"), "set out {items} by the bathtub"),
)
TEMPLATES = TEMPLATES + MORE_TEMPLATES
BY_ACTIVITY = {t.activity: t for t in TEMPLATES}
