"""Plans as step lists: splitting raw ActPlan-1K plan text into steps.

ActPlan-1K ships plans in two styles: one step per line (``plan_gold_*.txt``) or all steps on
one line separated by spaces (``finetuning_data.jsonl``: ``walk_to(x) grab(y) ...``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Union

# verb(args) with no nested parentheses; the verb may hold letters, digits, '_' and '-'.
_STEP_RE = re.compile(r"[A-Za-z_][\w\-]*\s*\([^()]*\)")


def split_steps(text: str) -> list[str]:
    """Split plan text into raw step strings, whitespace-normalised.

    Lines are steps when the text has several non-empty lines; otherwise ``verb(...)`` calls
    are steps. Text between calls that is not a call is kept as its own step, so garbage is
    scored as a failing step rather than silently dropped.
    """
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) > 1 and all(len(_STEP_RE.findall(ln)) <= 1 for ln in lines):
        return [" ".join(ln.split()) for ln in lines]
    steps: list[str] = []
    flat = " ".join(text.split())
    pos = 0
    for match in _STEP_RE.finditer(flat):
        gap = flat[pos:match.start()].strip(" ,;.")
        if gap:
            steps.append(gap)
        steps.append(" ".join(match.group(0).split()))
        pos = match.end()
    tail = flat[pos:].strip(" ,;.")
    if tail:
        steps.append(tail)
    return steps


# --------------------------------------------------------------------------------------------
# Step parsing and verb normalisation

#: canonical verb -> spellings seen in ActPlan-1K plans (after lower-casing, '-' -> '_').
#: The canonical name is itself always accepted. Keep canonical verbs in sync with
#: ``gala_core.evaluation.simulator.RULES`` (every canonical verb has exactly one rule there).
VERB_TABLE: dict[str, tuple[str, ...]] = {
    "walk_to": ("walk", "walkto", "go_to", "goto", "move_to", "navigate_to", "walk_towards",
                "approach"),
    "grab": ("pick_up", "pickup", "pick", "take", "grasp", "get", "collect", "remove",
             "pick_up_from", "take_out"),
    "place_inside": ("put_inside", "place_in", "put_in", "place_into", "put_into", "insert",
                     "place_inside_", "drop_in", "store_in", "pack"),
    "place_on_top": ("place_ontop", "put_on_top", "place_on", "put_on", "place_op_top",
                     "place_on_top_of", "put_on_top_of", "on_top", "place_onto", "place_back",
                     "place", "put", "hang", "set_on"),
    "place_next_to": ("put_next_to", "place_nextto", "next_to", "place_beside", "place_near",
                      "place_touching", "put_beside"),
    "place_under": ("put_under", "place_underneath", "place_beneath", "place_under_table",
                    "put_underneath"),
    "place_on_floor": ("put_on_floor", "place_onfloor", "drop", "put_down", "release",
                       "place_on_the_floor"),
    "open": ("open_door", "unlock", "cut_open"),
    "close": ("shut", "close_door", "lock"),
    "switch_on": ("turn_on", "toggle_on", "switch_in", "power_on", "plug_in", "start"),
    "switch_off": ("turn_off", "toggle_off", "power_off", "unplug", "stop"),
    "clean": ("clean_items", "clean_up", "tidy"),
    "wipe": ("wipe_inside", "wipe_interior", "wipe_left", "wipe_right", "wipe_down",
             "wipe_water", "mop_floor"),
    "scrub": ("scrape", "scrap", "scrape_ice", "rub", "scour"),
    "rinse": ("rinse_off",),
    "wash": ("wash_up",),
    "brush": ("brush_lint", "brush_lint_off", "brush_off_lint", "shake_off", "lint_roll"),
    "polish": ("wax", "buff", "shine"),
    "dust": ("dust_off",),
    "mop": (),
    "sweep": ("sweep_to", "vacuum"),
    "dry": ("dry_items", "wring", "wring_out", "towel_dry"),
    "slice": ("chop", "cut", "dice", "cut_up", "carve", "halve"),
    "cook": ("heat", "boil", "bake", "fry", "microwave", "toast", "grill", "roast"),
    "soak": ("wet", "dip", "dip_in", "dip_into", "dip_in_water", "fill_with_water", "fill", "moisten",
             "water", "dampen", "submerge"),
    "pour": ("pour_into", "pour_in", "spray"),
    "empty": ("empty_out", "dump"),
    "freeze": ("chill",),
    "thaw": ("defrost", "unfreeze"),
    "fold": (),
    "unfold": ("unwrap", "tear", "tear_open"),
    "iron": (),
    "apply": ("apply_to", "apply_soap", "apply_detergent", "apply_agent", "use"),
    "wait": ("wait_for", "wait_until"),
    "flush": (),
    "stir": ("mix",),
    "assemble": ("attach", "connect", "install"),
    "disassemble": ("detach", "disconnect"),
}

_ALIASES: dict[str, str] = {}
for _canon, _spellings in VERB_TABLE.items():
    _ALIASES[_canon] = _canon
    for _s in _spellings:
        _ALIASES.setdefault(_s, _canon)

_CALL_RE = re.compile(r"^\s*([A-Za-z_][\w\-]*)\s*\((.*)\)\s*$", re.DOTALL)
_BARE_RE = re.compile(r"^[A-Za-z_][\w\-]*$")


@dataclass(frozen=True)
class Step:
    """One parsed plan step.

    ``verb`` is canonical (a key of :data:`VERB_TABLE`) when ``known``; otherwise the
    lower-cased verb as written (``""`` for text that is no ``verb(args)`` call at all).
    ``args`` are stripped, free-text object references as the planner wrote them.
    """

    index: int
    raw: str
    verb: str
    args: tuple[str, ...]
    known: bool


def normalise_verb(verb: str) -> tuple[str, bool]:
    """``Switch-On`` -> (``switch_on``, True); an unknown verb -> (lower-cased verb, False)."""
    key = re.sub(r"[\s\-]+", "_", verb.strip().lower())
    if key in _ALIASES:
        return _ALIASES[key], True
    stripped = key.strip("_")
    if stripped in _ALIASES:
        return _ALIASES[stripped], True
    # "brush_lint_off", "wipe_down", "place_on_table": the longest known verb it starts with
    parts = stripped.split("_")
    for n in range(len(parts) - 1, 0, -1):
        prefix = "_".join(parts[:n])
        if prefix in _ALIASES and len(prefix) >= 3:
            return _ALIASES[prefix], True
    return key, False


def parse_step(raw: str, index: int = 0) -> Step:
    """Parse one raw step ``verb(arg, arg)``; never raises.

    Text that is not a call becomes a step with ``verb=""``, no args and ``known=False``.
    Arguments are split on commas; surrounding quotes and whitespace are stripped.
    """
    text = " ".join(str(raw).split())
    m = _CALL_RE.match(text)
    if not m:
        if _BARE_RE.match(text):  # "wait": a verb with no parentheses
            verb, known = normalise_verb(text)
            return Step(index, text, verb, (), known)
        return Step(index, text, "", (), False)
    verb, known = normalise_verb(m.group(1))
    inner = m.group(2).strip()
    args = tuple(a.strip().strip("'\"` ") for a in inner.split(",")) if inner else ()
    args = tuple(a for a in args if a)
    return Step(index, text, verb, args, known)


def parse_plan(plan: Union[str, Sequence[str]]) -> list[Step]:
    """Parse a plan given as text (either ActPlan-1K style) or as a list of raw steps.

    Steps are re-indexed from 0 in order. ``None``/empty input gives ``[]``.
    """
    if plan is None:
        return []
    raws = split_steps(plan) if isinstance(plan, str) else [str(s) for s in plan]
    return [parse_step(raw, i) for i, raw in enumerate(raws)]


def format_plan(steps: Iterable[Step], style: str = "line") -> str:
    """Render steps back as text: ``style="line"`` one per line, ``"inline"`` space-separated."""
    calls = [f"{s.verb}({', '.join(s.args)})" for s in steps]
    return ("\n" if style == "line" else " ").join(calls)


def verb_coverage(plans: Iterable[Union[str, Sequence[str], Sequence[Step]]]) -> dict:
    """Verb statistics over plans (text, raw-step lists or parsed steps).

    Returns ``{"steps", "known_steps", "occurrence_share", "distinct_verbs", "known_distinct",
    "distinct_share", "unknown": {verb: count}, "verbs": {written verb: count}}``. A "verb" is the
    lower-cased spelling as written (``Switch-off`` and ``switch-off`` count once); non-call text
    counts as the verb ``""``.
    """
    counts: dict[str, int] = {}
    known_of: dict[str, bool] = {}
    for plan in plans:
        steps = plan if (isinstance(plan, list) and plan and isinstance(plan[0], Step)) \
            else parse_plan(plan)  # type: ignore[arg-type]
        for step in steps:
            m = _CALL_RE.match(step.raw) or _BARE_RE.match(step.raw)
            written = (m.group(1) if m and m.groups() else (m.group(0) if m else "")).lower()
            counts[written] = counts.get(written, 0) + 1
            known_of[written] = step.known
    total = sum(counts.values())
    known_steps = sum(c for v, c in counts.items() if known_of[v])
    distinct = len(counts)
    known_distinct = sum(1 for v in counts if known_of[v])
    return {
        "steps": total,
        "known_steps": known_steps,
        "occurrence_share": known_steps / total if total else 1.0,
        "distinct_verbs": distinct,
        "known_distinct": known_distinct,
        "distinct_share": known_distinct / distinct if distinct else 1.0,
        "unknown": dict(sorted(((v, c) for v, c in counts.items() if not known_of[v]),
                               key=lambda kv: (-kv[1], kv[0]))),
        "verbs": dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))),
    }
