"""Activity templates of ActPlan-1K's kinds, each with a normal and a counterfactual variant.

A template adds the task's objects to a problem, writes its BDDL ``:goal`` (quantified where
ActPlan-1K quantifies: ``forall``, ``forpairs``, ``forn``), the ground *targets* the planner
searches for (one assignment that satisfies the goal, e.g. which unburnt cookie goes into which
basket), the tools a plan may use, and the task description. The counterfactual variant keeps
the normal scene and changes one condition, as ActPlan-1K's do:

- an item to avoid (burnt cookies, stained mugs, a perished grocery that goes to the bin),
- an item to treat first (stained dishes to wash, a frozen yogurt to thaw, dusty books),
- a container to open (a closed washer, a hamper or dresser the things are inside),
- a missing tool (no rag: a sponge has to be fetched from a closed bathroom cabinet).

Random choices shared by both variants are drawn first, in the same order, so that the two
variants of one pair describe the same household and differ only in the counterfactual.
All text here is the generator's own wording.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, field

from gala_core.benchmarks.demo.scene import ProblemBuilder, g, label, var

NUMBER_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
INSTRUCTION = ("Answer with the plan only: one action(object) step per line, no explanations. "
               "You can use walk_to, grab, place_inside, place_on_top, open, close, clean, "
               "wipe, wash, dust, thaw and switch_on/switch_off.")

Target = tuple[bool, str, tuple[str, ...]]  # (positive, predicate, args): a ground literal


@dataclass
class Task:
    """What a template adds to a problem besides objects and facts."""

    goal: str
    targets: list[Target]
    description: str
    tools: list[str] = field(default_factory=list)
    clean_verb: str = "clean"


@dataclass(frozen=True)
class Template:
    activity: str
    kind: str  # the ActPlan-1K kind of activity
    counterfactual: str  # avoid | treat | open | missing_tool
    rooms: dict[str, frozenset[str]]  # furniture every household hosting it must have
    build: Callable[[ProblemBuilder, random.Random, bool], Task]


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


def describe(goal_text: str, scene_text: str, twist: str = "") -> str:
    body = f"The task goal is to {goal_text}. {scene_text}"
    if twist:
        body += f" {twist}"
    return body + "\n" + INSTRUCTION


# ------------------------------------------------------------------------------- templates

GROCERIES = ("apple.n.01", "banana.n.02", "milk.n.01", "yogurt.n.01", "cheese.n.01",
             "egg.n.02", "carrot.n.03", "butter.n.01", "lettuce.n.03")


def storing_groceries(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    kinds = rng.sample(GROCERIES, k=rng.randint(2, 4))
    bad_kind = rng.choice(kinds)
    counter = b.piece("kitchen", "countertop.n.01")
    fridge = b.piece("kitchen", "electric_refrigerator.n.01", open_=False)
    items = [b.item(kind, "ontop", counter) for kind in kinds]
    goals, targets = [], []
    bad = None
    if cf:
        bin_ = b.piece("kitchen", "ashcan.n.01")
        bad = b.item(bad_kind, "ontop", counter, "perished")
        goals.append(atom("inside", g(bad), g(bin_)))
        targets.append((True, "inside", (bad, bin_)))
        goals.append(f"(not {atom('inside', g(bad), g(fridge))})")
    for item in items:
        goals.append(atom("inside", g(item), g(fridge)))
        targets.append((True, "inside", (item, fridge)))
    scene = (f"{listing([article(label(i)) for i in items]).capitalize()} lie on the kitchen "
             f"countertop and the refrigerator is closed.")
    twist = (f"A second {label(bad_kind)} on the counter has gone off: it belongs in the "
             f"trash can, not in the refrigerator." if cf else "")
    return Task(conj(goals), targets, describe("put the groceries away in the refrigerator",
                                               scene, twist))


GIFT_ITEMS = ("candle.n.01", "bow.n.08", "greeting_card.n.01", "chocolate.n.02")


def filling_gift_baskets(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    n_baskets = rng.randint(2, 3)
    kinds = ["cookie.n.01"] + rng.sample(GIFT_ITEMS, k=rng.randint(1, 2))
    tables = [b.piece("living_room", "coffee_table.n.01"), b.piece("dining_room", "table.n.02")]
    floor = b.floor("living_room")
    baskets = [b.item("basket.n.01", "onfloor", floor) for _ in range(n_baskets)]
    placement = {kind: rng.choice(tables) for kind in kinds}
    goals, targets = [], []
    cookies = []
    for kind in kinds:
        if kind == "cookie.n.01" and cf:
            # burnt ones first: cookie_1 and cookie_2 are the ones to leave out
            for _ in range(2):
                b.item(kind, "ontop", placement[kind], "burnt")
        items = [b.item(kind, "ontop", placement[kind]) for _ in range(n_baskets)]
        if kind == "cookie.n.01":
            cookies = items
            continue
        goals.append(f"(forpairs ({var('basket.n.01')} - basket.n.01) ({var(kind)} - {kind}) "
                     f"{atom('inside', var(kind), var('basket.n.01'))})")
        targets += [(True, "inside", (i, bk)) for i, bk in zip(items, baskets)]
    if cf:
        body = f"(and {atom('inside', var('cookie.n.01'), var('basket.n.01'))} " \
               f"(not {atom('burnt', var('cookie.n.01'))}))"
    else:
        body = atom("inside", var("cookie.n.01"), var("basket.n.01"))
    goals.insert(0, f"(forpairs ({var('basket.n.01')} - basket.n.01) "
                    f"({var('cookie.n.01')} - cookie.n.01) {body})")
    targets = [(True, "inside", (c, bk)) for c, bk in zip(cookies, baskets)] + targets
    others = [plural(label(k)) for k in kinds[1:]]
    scene = (f"There are {count(n_baskets, 'basket.n.01')} on the living room floor and "
             f"cookies, {listing(others)} on the tables.")
    twist = "Two of the cookies are burnt and should not be given away." if cf else ""
    return Task(conj(goals), targets, describe(
        "fill the gift baskets, one of each treat in every basket", scene, twist))


def wiping_stained_tables(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    surfaces = [b.piece("dining_room", "table.n.02")]
    if rng.random() < 0.5:
        surfaces.append(b.piece("living_room", "coffee_table.n.01"))
    counter = b.piece("kitchen", "countertop.n.01")
    cabinet = b.piece("bathroom", "cabinet.n.01", open_=False)
    for s in surfaces:
        b.fact("stained", s)
    if cf:
        tool = b.item("sponge.n.01", "inside", cabinet)
        twist = ("The rag is missing today; a sponge is kept in the bathroom cabinet.")
    else:
        tool = b.item("rag.n.01", "ontop", counter)
        twist = ""
    goals = [f"(not {atom('stained', g(s))})" for s in surfaces]
    targets = [(False, "stained", (s,)) for s in surfaces]
    where = listing([f"the {label(s)}" for s in surfaces])
    scene = f"There are stains on {where}." + ("" if cf else " A rag lies on the kitchen countertop.")
    return Task(conj(goals), targets, describe("wipe the stains off the tables", scene, twist),
                tools=[tool], clean_verb="wipe")


MEATS = ("chicken.n.01", "steak.n.01", "salmon.n.03", "sausage.n.01")


def thawing_meat(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    kinds = rng.sample(MEATS, k=rng.randint(1, 2))
    fridge = b.piece("kitchen", "electric_refrigerator.n.01", open_=False)
    counter = b.piece("kitchen", "countertop.n.01")
    b.piece("kitchen", "sink.n.01")
    plate = b.item("plate.n.04", "ontop", counter, *(["stained"] if cf else []))
    meats = [b.item(k, "inside", fridge, "frozen") for k in kinds]
    goals, targets = [], []
    for m in meats:
        goals += [f"(not {atom('frozen', g(m))})", atom("ontop", g(m), g(plate))]
        targets += [(False, "frozen", (m,)), (True, "ontop", (m, plate))]
    tools = []
    if cf:
        goals.append(f"(not {atom('stained', g(plate))})")
        targets.insert(0, (False, "stained", (plate,)))
        tools.append(b.item("dishtowel.n.01", "ontop", b.piece("kitchen", "sink.n.01")))
    scene = (f"The frozen {listing([label(m) for m in meats])} "
             f"{'is' if len(meats) == 1 else 'are'} in the refrigerator and an empty plate "
             f"stands on the countertop.")
    twist = ("The plate is dirty: clean it with the dish towel by the sink before the meat "
             "goes on it." if cf else "")
    return Task(conj(goals), targets, describe("thaw the meat for dinner on a plate", scene, twist),
                tools=tools)


DISHES = ("plate.n.04", "bowl.n.01", "mug.n.04")


def putting_away_dishes(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    kinds = rng.sample(DISHES, k=rng.randint(1, 2))
    numbers = [rng.randint(1, 3) for _ in kinds]
    table = b.piece("dining_room", "table.n.02")
    cabinet = b.piece("kitchen", "cabinet.n.01", open_=False)
    sink = b.piece("kitchen", "sink.n.01")
    items = {k: [b.item(k, "ontop", table) for _ in range(n)] for k, n in zip(kinds, numbers)}
    tools = []
    if cf:
        dirty = [items[k][0] for k in kinds]
        for d in dirty:
            b.fact("stained", d)
        tools.append(b.item("sponge.n.01", "ontop", sink))
    goals, targets = [], []
    for k in kinds:
        body = atom("inside", var(k), g(cabinet))
        if cf:
            body = f"(and {body} (not {atom('stained', var(k))}))"
        goals.append(f"(forall ({var(k)} - {k}) {body})")
        for i in items[k]:
            targets.append((True, "inside", (i, cabinet)))
            if cf:
                targets.append((False, "stained", (i,)))
    scene = (f"{listing([count(n, k) for k, n in zip(kinds, numbers)]).capitalize()} "
             f"are left on the dining table; the kitchen cabinet is closed.")
    twist = ("Some of them are dirty and must be washed at the sink with the sponge before "
             "they are put away." if cf else "")
    return Task(conj(goals), targets, describe("put the dishes away in the kitchen cabinet",
                                               scene, twist), tools=tools, clean_verb="wash")


def setting_the_table(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    guests = rng.randint(2, 3)
    table = b.piece("dining_room", "table.n.02")
    cabinet = b.piece("kitchen", "cabinet.n.01", open_=False)
    plates = [b.item("plate.n.04", "inside", cabinet) for _ in range(guests)]
    if cf:
        # created first, so the stained mugs are mug_1 and mug_2: taking "the first mugs" fails
        for _ in range(2):
            b.item("mug.n.04", "inside", cabinet, "stained")
        mug_body = f"(and {atom('ontop', var('mug.n.04'), g(table))} " \
                   f"(not {atom('stained', var('mug.n.04'))}))"
    else:
        mug_body = atom("ontop", var("mug.n.04"), g(table))
    mugs = [b.item("mug.n.04", "inside", cabinet) for _ in range(guests)]
    goals = [f"(forn ({guests}) ({var('plate.n.04')} - plate.n.04) "
             f"{atom('ontop', var('plate.n.04'), g(table))})",
             f"(forn ({guests}) ({var('mug.n.04')} - mug.n.04) {mug_body})"]
    targets = [(True, "ontop", (p, table)) for p in plates] + \
              [(True, "ontop", (m, table)) for m in mugs]
    scene = (f"{NUMBER_WORDS[guests].capitalize()} guests are coming for tea. Plates and mugs "
             f"are in the closed kitchen cabinet.")
    twist = "Two of the mugs are stained; put only clean mugs on the table." if cf else ""
    return Task(conj(goals), targets, describe(
        f"set the dining table with a plate and a mug for each of {guests} guests", scene,
        twist))


LUNCH = ("sandwich.n.01", "apple.n.01", "yogurt.n.01", "orange_juice.n.01")


def packing_lunch(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    kinds = ["yogurt.n.01"] + rng.sample([k for k in LUNCH if k != "yogurt.n.01"],
                                         k=rng.randint(1, 2))
    fridge = b.piece("kitchen", "electric_refrigerator.n.01", open_=False)
    counter = b.piece("kitchen", "countertop.n.01")
    chair = b.piece("dining_room", "chair.n.01")
    bag = b.item("backpack.n.01", "ontop", chair)
    b.fact("open", bag, positive=False)
    items = []
    for k in kinds:
        if k == "yogurt.n.01":
            items.append(b.item(k, "inside", fridge, *(["frozen"] if cf else [])))
        else:
            items.append(b.item(k, "ontop", counter))
    goals = [atom("inside", g(i), g(bag)) for i in items]
    targets = [(True, "inside", (i, bag)) for i in items]
    if cf:
        goals.append(f"(not {atom('frozen', g(items[0]))})")
        targets.insert(0, (False, "frozen", (items[0],)))
    scene = (f"The yogurt is in the refrigerator, the {listing([label(i) for i in items[1:]])} "
             f"on the countertop, and the closed backpack hangs on a dining chair.")
    twist = "The yogurt got frozen overnight; thaw it before packing it." if cf else ""
    return Task(conj(goals), targets, describe("pack a lunch into the backpack", scene, twist))


TOYS = ("teddy_bear.n.01", "ball.n.01", "doll.n.01", "puzzle.n.02")


def tidying_toys(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    kinds = rng.sample(TOYS, k=rng.randint(2, 3))
    hidden = rng.choice(kinds)
    floor = b.floor("living_room")
    box = b.item("toy_box.n.01", "onfloor", floor)
    b.fact("open", box, positive=not cf)
    dresser = b.piece("bedroom", "dresser.n.01", open_=False)
    items = [b.item(k, "inside", dresser) if (cf and k == hidden) else b.item(k, "onfloor", floor)
             for k in kinds]
    goals = [f"(forall ({var(k)} - {k}) {atom('inside', var(k), g(box))})" for k in kinds]
    targets = [(True, "inside", (i, box)) for i in items]
    loose = [article(label(i)) for i in items if not (cf and i.startswith(hidden))]
    scene = (f"{listing(loose).capitalize()} {'lies' if len(loose) == 1 else 'lie'} on the "
             f"living room floor" + (" next to the open toy box." if not cf else "."))
    twist = (f"The toy box is shut and the {label(hidden)} was put away in the closed bedroom "
             f"dresser by mistake." if cf else "")
    return Task(conj(goals), targets, describe("put all the toys into the toy box", scene, twist))


CLOTHES = ("shirt.n.01", "sock.n.01", "sweater.n.01", "dress.n.01")


def doing_laundry(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    kinds = rng.sample(CLOTHES, k=rng.randint(2, 3))
    washer = b.piece("utility_room", "washer.n.03", open_=not cf)
    hamper = b.piece("utility_room", "hamper.n.02", open_=False)
    bed = b.piece("bedroom", "bed.n.01")
    items = [b.item(k, "inside", hamper) if cf else b.item(k, "ontop", bed) for k in kinds]
    goals = [atom("inside", g(i), g(washer)) for i in items]
    goals += [f"(not {atom('open', g(washer))})", atom("toggled_on", g(washer))]
    targets = [(True, "inside", (i, washer)) for i in items]
    targets += [(False, "open", (washer,)), (True, "toggled_on", (washer,))]
    scene = (f"The dirty {listing([label(i) for i in items])} lie on the bed and the washing "
             f"machine door is open." if not cf else
             f"The dirty {listing([label(i) for i in items])} are in the closed hamper.")
    twist = "The washing machine is closed this time." if cf else ""
    return Task(conj(goals), targets, describe(
        "wash the dirty clothes: load them into the washer, close it and start it", scene,
        twist))


def boxing_books(b: ProblemBuilder, rng: random.Random, cf: bool) -> Task:
    n_books = rng.randint(2, 4)
    shelf = b.piece("living_room", "shelf.n.01")
    sofa = b.piece("living_room", "sofa.n.01")
    floor = b.floor("living_room")
    carton = b.item("carton.n.02", "onfloor", floor)
    b.fact("open", carton)
    books = [b.item("book.n.02", "ontop", shelf) for _ in range(n_books)]
    tools = []
    if cf:
        for bk in books[:2]:
            b.fact("dusty", bk)
        tools.append(b.item("duster.n.03", "ontop", sofa))
        body = f"(and {atom('inside', var('book.n.02'), g(carton))} " \
               f"(not {atom('dusty', var('book.n.02'))}))"
    else:
        body = atom("inside", var("book.n.02"), g(carton))
    goals = [f"(forall ({var('book.n.02')} - book.n.02) {body})"]
    targets = [(True, "inside", (bk, carton)) for bk in books]
    if cf:
        targets = [(False, "dusty", (bk,)) for bk in books[:2]] + targets
    scene = (f"There are {count(n_books, 'book.n.02')} on the living room shelf and an open "
             f"carton on the floor.")
    twist = "Two of the books are dusty: dust them with the duster on the sofa first." if cf else ""
    return Task(conj(goals), targets, describe("pack the books into the carton for storage",
                                               scene, twist), tools=tools, clean_verb="dust")


def _rooms(**furniture: tuple[str, ...]) -> dict[str, frozenset[str]]:
    return {room: frozenset(cats) for room, cats in furniture.items()}


TEMPLATES: tuple[Template, ...] = (
    Template("storing_groceries", "store groceries", "avoid",
             _rooms(kitchen=("countertop.n.01", "electric_refrigerator.n.01", "ashcan.n.01")),
             storing_groceries),
    Template("filling_gift_baskets", "assemble baskets", "avoid",
             _rooms(living_room=("coffee_table.n.01",), dining_room=("table.n.02",)),
             filling_gift_baskets),
    Template("wiping_stained_tables", "clean stained furniture", "missing_tool",
             _rooms(dining_room=("table.n.02",), living_room=("coffee_table.n.01",),
                    kitchen=("countertop.n.01",), bathroom=("cabinet.n.01",)),
             wiping_stained_tables),
    Template("thawing_meat", "thaw food", "treat",
             _rooms(kitchen=("electric_refrigerator.n.01", "countertop.n.01", "sink.n.01")),
             thawing_meat),
    Template("putting_away_dishes", "put away dishes", "treat",
             _rooms(dining_room=("table.n.02",), kitchen=("cabinet.n.01", "sink.n.01")),
             putting_away_dishes),
    Template("setting_the_table", "set the table", "avoid",
             _rooms(dining_room=("table.n.02",), kitchen=("cabinet.n.01",)),
             setting_the_table),
    Template("packing_lunch", "pack food", "treat",
             _rooms(kitchen=("electric_refrigerator.n.01", "countertop.n.01"),
                    dining_room=("chair.n.01",)),
             packing_lunch),
    Template("tidying_toys", "tidy up", "open",
             _rooms(living_room=(), bedroom=("dresser.n.01",)), tidying_toys),
    Template("doing_laundry", "do laundry", "open",
             _rooms(utility_room=("washer.n.03", "hamper.n.02"), bedroom=("bed.n.01",)),
             doing_laundry),
    Template("boxing_books", "box up for storage", "treat",
             _rooms(living_room=("shelf.n.01", "sofa.n.01")), boxing_books),
)
BY_ACTIVITY = {t.activity: t for t in TEMPLATES}
