"""Plans as step lists: splitting raw ActPlan-1K plan text into steps.

ActPlan-1K ships plans in two styles: one step per line (``plan_gold_*.txt``) or all steps on
one line separated by spaces (``finetuning_data.jsonl``: ``walk_to(x) grab(y) ...``).
"""

from __future__ import annotations

import difflib
import functools
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Union

import numpy as np

#: Bounds applied before any regex sees plan text, so that no input can stall scoring: a plan
#: longer than :data:`MAX_PLAN_CHARS` is cut there, one with more than :data:`MAX_PLAN_STEPS`
#: steps keeps the first ones, and a step longer than :data:`MAX_STEP_CHARS` is kept cut (it
#: then fails as "not an action"). Every cut is recorded as a trailing step (see
#: :func:`split_steps`), so a bounded plan never scores as if it were the whole text. The
#: shipped ActPlan-1K plans stay well inside them (longest: 91 steps, 65 characters a step,
#: 2,172 characters a plan).
MAX_PLAN_CHARS = 3_000
MAX_PLAN_STEPS = 150
MAX_STEP_CHARS = 500
#: The raw text of the step that records a cut starts with this.
CUT_MARK = "<plan cut:"

# verb(args) with no nested parentheses; the verb may hold letters, digits, '_' and '-'.
# Linear: a match starts only where a word starts (the look-behind), and every part is a
# disjoint class, so a failed start costs its own word and never backtracks across others.
_STEP_RE = re.compile(r"(?<![\w\-])[A-Za-z_][\w\-]*\s*\([^()]*\)")


def _cut_step(kind: str, kept: int, total: int) -> str:
    return f"{CUT_MARK} {kind}: kept {kept} of {total}>"


def _bound_step(step: str) -> str:
    """One step whitespace-normalised, cut to MAX_STEP_CHARS plus a note of the cut."""
    text = " ".join(str(step).split())
    if len(text) <= MAX_STEP_CHARS:
        return text
    mark = text.rfind(" " + CUT_MARK)
    if 0 <= mark <= MAX_STEP_CHARS and len(text) - mark <= 80:
        return text  # already bounded (idempotent)
    head = text[:MAX_STEP_CHARS].rstrip()
    return f"{head} {_cut_step('step characters', MAX_STEP_CHARS, len(text))}"


def bound_steps(steps: Sequence[str]) -> list[str]:
    """Raw steps, each bounded and non-empty, at most MAX_PLAN_STEPS of them; a cut of the
    step count is appended as a step of its own (see :func:`split_steps`). Idempotent: cut
    records already at the end are kept, not counted as steps."""
    body = list(steps)
    marks: list[str] = []
    while body and len(marks) < 3 and str(body[-1]).startswith(CUT_MARK):
        marks.insert(0, str(body.pop())[:MAX_STEP_CHARS])
    kept = [b for b in (_bound_step(s) for s in body[:MAX_PLAN_STEPS]) if b]
    if len(body) > MAX_PLAN_STEPS:
        kept.append(_cut_step("steps", MAX_PLAN_STEPS, len(body)))
    return kept + marks


def split_steps(text: str) -> list[str]:
    """Split plan text into raw step strings, whitespace-normalised and bounded.

    Lines are steps when the text has several non-empty lines; otherwise ``verb(...)`` calls
    are steps. Text between calls that is not a call is kept as its own step, so garbage is
    scored as a failing step rather than silently dropped. Text beyond :data:`MAX_PLAN_CHARS`,
    steps beyond :data:`MAX_PLAN_STEPS` and step text beyond :data:`MAX_STEP_CHARS` are cut
    before any regex runs; each cut appends a step starting with :data:`CUT_MARK` that names
    what was cut (it scores as a failing step).
    """
    text = str(text)
    cut_chars = len(text) > MAX_PLAN_CHARS
    total_chars = len(text)
    if cut_chars:
        text = text[:MAX_PLAN_CHARS]
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) > 1 and all(len(ln) > MAX_STEP_CHARS or len(_STEP_RE.findall(ln)) <= 1
                              for ln in lines):
        steps = bound_steps(lines)
    else:
        raw: list[str] = []
        flat = " ".join(text.split())
        pos = 0
        for match in _STEP_RE.finditer(flat):
            gap = flat[pos:match.start()].strip(" ,;.")
            if gap:
                raw.append(gap)
            raw.append(" ".join(match.group(0).split()))
            pos = match.end()
            if len(raw) > MAX_PLAN_STEPS:
                break
        tail = flat[pos:].strip(" ,;.")
        if tail and len(raw) <= MAX_PLAN_STEPS:
            raw.append(tail)
        steps = bound_steps(raw)
    if cut_chars:
        steps.append(_cut_step("plan characters", MAX_PLAN_CHARS, total_chars))
    return steps


# --------------------------------------------------------------------------------------------
# Step parsing and verb normalisation

#: canonical verb -> the other spellings written in ActPlan-1K *train* plans (after
#: lower-casing, '-' -> '_'); the canonical name is itself always accepted. Spellings seen only
#: in val plans stay out (val is held out), and so do synonyms no plan writes: any other
#: spelling reaches its verb through :func:`normalise_verb`'s generic rules (known prefix, edit
#: distance, MiniLM nearest spelling). Keep canonical verbs in sync with
#: ``gala_core.evaluation.simulator.RULES`` (every canonical verb has exactly one rule there).
VERB_TABLE: dict[str, tuple[str, ...]] = {
    "walk_to": (),
    "grab": ("collect",),
    "place_inside": (),
    "place_on_top": ("place_op_top", "on_top", "place_back", "place", "hang"),
    "place_next_to": ("next_to", "place_touching"),
    "place_under": ("place_underneath", "place_under_table"),
    "place_on_floor": (),
    "open": ("cut_open",),
    "close": (),
    "switch_on": ("turn_on", "switch_in"),
    "switch_off": ("turn_off",),
    "clean": ("clean_items",),
    "wipe": ("wipe_inside", "wipe_interior", "wipe_left", "wipe_right", "wipe_water"),
    "scrub": ("scrape", "scrap", "scrape_ice", "rub"),
    "rinse": (),
    "wash": (),
    "brush": ("brush_lint", "brush_lint_off", "brush_off_lint", "shake_off"),
    "polish": ("wax",),
    "dust": (),
    "mop": (),
    "sweep": (),
    "dry": ("dry_items", "wring", "wring_out"),
    "slice": ("cut",),
    "cook": (),
    "soak": ("wet", "dip", "dip_in", "fill_with_water", "fill", "water"),
    "pour": ("pour_into",),
    "empty": (),
    "freeze": (),
    "thaw": ("defrost",),
    "fold": (),
    "unfold": ("tear",),
    "iron": (),
    "apply": ("apply_to", "apply_detergent", "use"),
    "wait": ("wait_for", "wait_until"),
    "flush": (),
    "stir": (),
    "assemble": (),
    "disassemble": (),
}

#: Generic rules for a spelling not in the table (tests/test_plans.py measures them):
#: difflib ratio to a known spelling (typos: ``plcae_inside``), then the cosine of the MiniLM
#: embeddings of the spelling and its nearest known spelling (``put_inside`` -> ``place_inside``).
#: The cosine bound was chosen on train alone, by leaving each train spelling out of the table
#: in turn (the prefix and edit-distance rules first): 33 of 47 reach their verb, 6 a wrong one,
#: at any bound from 0.6 to 0.7; 30 / 3 at 0.8.
VERB_EDIT_RATIO = 0.9
VERB_EMBED_COSINE = 0.7
#: A known placing prefix followed by one of these words takes the relation's verb.
_RELATION_WORDS = {
    **dict.fromkeys(("in", "into", "inside"), "place_inside"),
    **dict.fromkeys(("on", "onto", "ontop"), "place_on_top"),
    **dict.fromkeys(("under", "underneath", "beneath", "below"), "place_under"),
    **dict.fromkeys(("next", "nextto", "beside", "near", "by"), "place_next_to"),
}
#: Longer verbs are not compared (they are garbage, and comparing them would cost).
_MAX_VERB_CHARS = 40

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
    """``Switch-On`` -> (``switch_on``, True); an unknown verb -> (lower-cased verb, False).

    A spelling not in :data:`VERB_TABLE` is mapped by generic rules, in order: the longest known
    spelling it starts with (``wipe_down`` -> ``wipe``), a known spelling within
    :data:`VERB_EDIT_RATIO` (typos), the known spelling whose MiniLM embedding is nearest when
    the cosine is at least :data:`VERB_EMBED_COSINE` (synonyms; skipped when the model is not
    installed).
    """
    key = re.sub(r"[\s\-]+", "_", verb.strip().lower()[:4 * _MAX_VERB_CHARS])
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
            if parts[n] in _RELATION_WORDS:
                # "place_in" is not "place" (on top): a placing verb takes its relation's verb
                if _ALIASES[prefix].startswith("place_"):
                    return _RELATION_WORDS[parts[n]], True
                break
            return _ALIASES[prefix], True
    canon = _generic_verb(stripped)
    if canon is not None:
        return canon, True
    return key, False


@functools.lru_cache(maxsize=4096)
def _generic_verb(spelling: str) -> str | None:
    """The canonical verb of an unseen spelling by edit distance or MiniLM, or None."""
    if not spelling or len(spelling) > _MAX_VERB_CHARS or not re.fullmatch(r"[a-z_]+", spelling):
        return None
    close = difflib.get_close_matches(spelling, list(_ALIASES), n=1, cutoff=VERB_EDIT_RATIO)
    if close:
        return _ALIASES[close[0]]
    table = _alias_embeddings()
    if table is None:
        return None
    model, names, matrix = table
    from gala_core.embeddings import torch_threads

    with torch_threads(1):  # as the shared embedder's own calls (embeddings.py)
        vec = np.asarray(model.encode([spelling.replace("_", " ")], show_progress_bar=False)[0],
                         dtype=np.float64)
    vec = vec / (np.linalg.norm(vec) or 1.0)
    sims = matrix @ vec
    best = int(np.argmax(sims))
    return _ALIASES[names[best]] if float(sims[best]) >= VERB_EMBED_COSINE else None


@functools.lru_cache(maxsize=1)
def _alias_embeddings():
    """(MiniLM model, known spellings, their unit embeddings), or None without the model.

    The model is called directly, not through the shared embedder's text cache: verb
    spellings must not decide the vectors that grounding and LCS later read for the same text.
    """
    try:
        from gala_core.embeddings import shared_embedder

        embedder = shared_embedder()
        model = embedder.model
        names = sorted(_ALIASES)
        with embedder.threads():  # the embedder's thread count, not the caller's
            matrix = np.asarray(model.encode([n.replace("_", " ") for n in names],
                                             show_progress_bar=False), dtype=np.float64)
    except Exception:  # noqa: BLE001 - no model installed: the generic rule stops at edit distance
        return None
    matrix = matrix / np.maximum(np.linalg.norm(matrix, axis=1, keepdims=True), 1e-12)
    return model, names, matrix


def parse_step(raw: str, index: int = 0) -> Step:
    """Parse one raw step ``verb(arg, arg)``; never raises.

    Text that is not a call becomes a step with ``verb=""``, no args and ``known=False``.
    Arguments are split on commas; surrounding quotes and whitespace are stripped.
    """
    text = _bound_step(raw)  # bounded before any regex sees it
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

    Steps are re-indexed from 0 in order. ``None``/empty input gives ``[]``. The plan is
    bounded first (:data:`MAX_PLAN_STEPS`, :data:`MAX_STEP_CHARS`, :data:`MAX_PLAN_CHARS`),
    every cut recorded as a trailing step whose raw text starts with :data:`CUT_MARK`.
    """
    if plan is None:
        return []
    raws = split_steps(plan) if isinstance(plan, str) else bound_steps([str(s) for s in plan])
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
