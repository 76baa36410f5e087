"""Grounding free-text plan arguments to BDDL instances.

A planner writes ``basket_1``, ``basket1``, ``cookie``, ``table_with_cookies``,
``bread_on_countertop``, ``refrigerator`` or ``kitchen``; the simulator needs
``basket.n.01_1``, ``cookie.n.01_3``, ``table.n.02_1``, ``electric_refrigerator.n.01_1`` or the
room ``kitchen``. :class:`Grounder` resolves one argument at a time, deterministically, and
returns a :class:`Grounding` whose :meth:`Grounding.record` goes into the per-step trace.

Resolution order (first that applies wins):

1. a declared instance name (``cookie.n.01_1``, with or without ``?``) -> ``how="instance"``;
2. a room named in ``(inroom ...)`` facts (``living_room``, ``living room``) -> ``"room"``;
3. the whole text as a category reference (see below), optionally with an index suffix
   (``basket_1``, ``basket1``, ``basket.n.01``): the k-th instance when it exists;
4. a relational reference ``HEAD_<rel>_OTHER`` with rel in on/in/inside/from/under/next_to/
   near/with/by/at (``bread_on_countertop``, ``table_with_cookies``): instances of HEAD
   that stand in that relation to an instance of OTHER in the *current* state are preferred
   (``+rel``); if none does, the relation is dropped and noted (``+rel-unmet``).

A category reference is matched, in order, by
``lemma`` (text == lemma, plurals folded: ``cookies`` -> ``cookie``; failing that, text == one
of the category's aliases in the bddl package's taxonomy: ``fridge``), ``lemma-parts``
(one's words contain the other's, head word first: ``refrigerator`` -> ``electric_refrigerator``,
``dining_room_table`` -> ``table``) and ``embedding`` (cosine of all-MiniLM-L6-v2 embeddings of
the text and each category label >= ``threshold``).

Among a category's instances, the choice depends on the argument's role in the step:
``held`` prefers an instance in hand; ``grab`` prefers one that is not held, not already placed by
the agent, and reachable from the agent's location; ``target`` prefers the instance the agent
is at, then one in the agent's room. Ties break on declaration order (lowest index), so
grounding is deterministic.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

import numpy as np

from gala_core.data import taxonomy
from gala_core.data.bddl import NON_OBJECT_CATEGORIES, BddlProblem, category_label
from gala_core.evaluation.intended import (
    letter_index,
    room_alias,
    split_compound,
    state_filter,
)

ROLES = ("any", "grab", "held", "target")

_REL_WORDS = {
    "on": ("ontop", "inside", "onfloor", "under"),  # "bread_on_countertop": placed on/at it
    "ontop": ("ontop",),
    "on_top_of": ("ontop",),
    "in": ("inside",),
    "inside": ("inside",),
    "into": ("inside",),
    "from": ("ontop", "inside", "onfloor", "under"),
    "at": ("ontop", "inside", "onfloor", "under", "nextto"),
    "under": ("under",),
    "next_to": ("nextto",),
    "near": ("nextto", "ontop", "inside"),
    "by": ("nextto",),
    "beside": ("nextto",),
    "with": ("has",),  # table_with_cookies: the OTHER is on/in the HEAD
    "of": ("has",),
    "containing": ("has",),
}
#: Distinct texts one Grounder (one plan's simulation) may ground by embedding; later ones
#: are not grounded ("no-match"). The shipped plans (all four sources, train + val) need at
#: most 10, 0.7 on average.
MAX_EMBEDDED_TEXTS = 24

_REL_RE = re.compile(
    r"^(?P<head>.+?)_(?P<rel>on_top_of|next_to|ontop|inside|into|in|on|from|at|under|near|by|"
    r"beside|with|of|containing)_(?P<other>.+)$"
)
_INDEX_RE = re.compile(r"^(?P<base>.*?[a-z])_?(?P<k>\d+)$")
_SYNSET_REF_RE = re.compile(r"^(?P<lemma>.+?)\.n\.(?P<nn>\d+)(?:_(?P<k>\d+))?$")
_ORDINALS = {"first": "1", "second": "2", "third": "3", "fourth": "4", "fifth": "5",
             "sixth": "6", "seventh": "7", "eighth": "8", "ninth": "9", "tenth": "10"}
_STATE_WORDS = {"sliced", "chopped", "diced", "frozen", "thawed", "soaked", "wet", "dry",
                "dirty", "clean", "cleaned", "stained", "dusty", "burnt", "burned", "cooked",
                "raw", "empty", "full", "opened", "closed", "used", "new", "old"}
_STOP = {"the", "a", "an", "some", "all", "each", "every", "other", "remaining"}


class StateView(Protocol):
    """What grounding reads from the simulator's state (see ``simulator.WorldState``)."""

    held: list[str]
    agent_at: str | None
    placed: set[str]

    def can_reach(self, obj: str) -> bool: ...

    def room_of(self, obj: str) -> str | None: ...

    def relation(self, rel: str, a: str, b: str) -> bool: ...


@dataclass
class Grounding:
    """The outcome of grounding one argument; ``instance`` is None when unresolvable."""

    arg: str
    instance: str | None
    how: str
    reason: str | None = None
    category: str | None = None
    is_room: bool = False
    score: float | None = None
    group: tuple[str, ...] = ()  # a plural reference ("strawberries"): every instance meant

    def record(self) -> dict[str, Any]:
        rec: dict[str, Any] = {"arg": self.arg, "instance": self.instance, "how": self.how}
        if self.group:
            rec["group"] = list(self.group)
        if self.reason:
            rec["reason"] = self.reason
        if self.score is not None:
            rec["score"] = round(float(self.score), 3)
        return rec


def _plain_words(arg: str) -> list[str]:
    """The lower-case words of an argument, punctuation and stop words dropped."""
    text = str(arg).strip().strip("'\"`").lower()
    text = text.lstrip("?")
    text = re.sub(r"[\s\-/]+", "_", text)
    text = re.sub(r"[^a-z0-9_.']", "", text)
    return [w for w in text.split("_") if w and w not in _STOP]


def name_key(arg: str, problem: BddlProblem) -> str:
    """The key a name is bound under for the rest of a plan (intended reading): the normalised
    text plus the initial-state facts its state words ask for (:func:`state_filter`), so
    ``dusty_shoe_1`` and ``stained_shoe_1``, which tell two different shoes apart, keep two
    bindings; a state word no instance has at ``:init`` only describes and is left out."""
    return "+".join((normalise_text(arg),) + tuple(sorted(state_filter(arg, problem))))


def normalise_text(arg: str) -> str:
    """``The Dining-Room Table `` -> ``dining_room_table``."""
    words = _plain_words(arg)
    # "soaked_rag", "cherry2_sliced", "frozen_fish1": a state word describes, it does not name
    kept = [w for w in words if w not in _STATE_WORDS]
    if kept and kept != words:
        words = kept
        if len(words) > 1 and re.fullmatch(r"[a-z]+\d+", words[0]) and not any(
                c.isdigit() for c in "".join(words[1:])):
            m = re.fullmatch(r"([a-z]+)(\d+)", words[0])
            words = [m.group(1)] + words[1:] + [m.group(2)]
    # "first_cabinet" -> "cabinet_1": an ordinal is an index
    if len(words) > 1 and words[0] in _ORDINALS:
        words = words[1:] + [_ORDINALS[words[0]]]
    return "_".join(words)


def singular(word: str) -> str:
    """Crude English singular for one word: ``cookies``->``cookie``, ``boxes``->``box``."""
    if len(word) > 4 and word.endswith("ies"):
        # cookies -> cookie, movies -> movie; berries -> berry, candies -> candy
        return word[:-1] if word[-4] in "kvw" else word[:-3] + "y"
    if len(word) > 4 and word.endswith(("ches", "shes", "xes", "sses", "oes")):
        return word[:-2]
    if len(word) > 3 and word.endswith("s") and not word.endswith(("ss", "us", "is")):
        return word[:-1]
    return word


@lru_cache(maxsize=1 << 16)
def _words(text: str) -> tuple[str, ...]:
    # cached: grounding compares every category's lemma and aliases with each argument, the
    # same few hundred names millions of times over a benchmark's plans
    return tuple(singular(w) for w in text.split("_") if w)


def _trailing_index(text: str) -> tuple[str, str]:
    """("floor_corridor", "2") for "floor_corridor2" or "floor_corridor_2"; (text, "")
    without a trailing number."""
    body = text.rstrip("0123456789")
    return body.rstrip("_"), text[len(body):]


def _index_key(instance: str) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", instance)
    return (int(m.group(1)) if m else 0, instance)


class Grounder:
    """Resolve free-text arguments to instances of one BDDL problem.

    ``threshold`` is the cosine cut-off of the embedding fallback
    (``params.yaml: evaluate.grounding_threshold``); ``embedder`` is a
    ``gala_core.embeddings.TextEmbedder`` (or anything with ``encode(list[str])`` returning unit
    vectors); with ``embedder=None`` the embedding step is skipped.
    Results are cached per (text, role, state-fingerprint) only for stateless lookups.
    """

    def __init__(self, problem: BddlProblem, *, embedder: Any = None, threshold: float = 0.6,
                 max_embedded_texts: int | None = MAX_EMBEDDED_TEXTS):
        self.problem = problem
        #: (atom, wanted truth) of the goal, for :meth:`_goal_need`; empty = no goal tie-break
        #: (the strict reading). Set by the simulator under ``reading: faithful``.
        self.goal_literals: list = []
        #: categories a bare category name stands for as a whole ("grab(plate)" = the plates):
        #: set by the simulator under ``reading: faithful`` to the categories with several
        #: instances that the plan never tells apart (no index, no instance name)
        self.group_categories: set[str] = set()
        #: the intended reading's naming rules (gala_core/evaluation/intended.py): set by the
        #: simulator under ``reading: intended``
        self.intended = False
        #: the plan's initial state (set by the simulator under every reading; the room-indexed
        #: names of :meth:`_indexed_in_room` count a room's instances in it, and the intended
        #: reading's rules read it)
        self.initial: StateView | None = None
        #: the plan's normalised argument texts (set by the simulator), for the numbering
        #: of relational names (:meth:`_counted_in_relation`)
        self.plan_texts: frozenset[str] = frozenset()
        self._plan_indices: dict[tuple, set[int]] = {}
        self._init_unary: set[tuple[str, str]] | None = None
        self.max_embedded_texts = max_embedded_texts
        self.embedded_texts = 0
        self.embedder = embedder
        self.threshold = float(threshold)
        self.by_category: dict[str, list[str]] = {}
        for inst, cat in problem.objects.items():
            if cat == "agent.n.01":
                continue
            self.by_category.setdefault(cat, []).append(inst)
        for cat in self.by_category:
            self.by_category[cat].sort(key=_index_key)
        self.categories = list(self.by_category)
        self.lemma_of = {c: c.split(".n.")[0].lower() for c in self.categories}
        self.aliases_of = {c: tuple(a.lower() for a in taxonomy.aliases(c))
                           for c in self.categories}
        self.rooms = sorted(set(problem.rooms.values()))
        self._cat_cache: dict[str, tuple[list[str], str, float | None]] = {}
        self._label_vecs: np.ndarray | None = None

    # -- categories ---------------------------------------------------------------------------

    def exact_categories(self, text: str) -> list[str]:
        """Categories whose lemma, or failing that one of whose taxonomy aliases
        (``fridge`` for ``electric_refrigerator.n.01``, :func:`gala_core.data.taxonomy.aliases`),
        is ``text`` (plurals folded)."""
        words = _words(text)
        by_lemma = [c for c in self.categories
                    if self.lemma_of[c] == text or _words(self.lemma_of[c]) == words]
        if by_lemma:
            return by_lemma
        return [c for c in self.categories
                if any(a == text or _words(a) == words for a in self.aliases_of[c])]

    def match_categories(self, text: str) -> tuple[list[str], str, float | None]:
        """Categories a normalised text refers to, best first, with how and (embedding) score."""
        if text in self._cat_cache:
            return self._cat_cache[text]
        result = self._match_categories(text)
        self._cat_cache[text] = result
        return result

    def _match_categories(self, text: str) -> tuple[list[str], str, float | None]:
        if not text:
            return [], "empty", None
        words = _words(text)
        exact = self.exact_categories(text)
        if exact:
            return exact, "lemma", None
        # lemma parts: one word set inside the other; prefer a shared head word, then overlap
        scored: list[tuple[tuple, str]] = []
        for c in self.categories:
            lw = _words(self.lemma_of[c])
            sw, sl = set(words), set(lw)
            if not (sl <= sw or sw <= sl):
                # also allow compound spellings: "countertop" vs "counter", "dishtowel"
                joined_t, joined_l = "".join(words), "".join(lw)
                if not (joined_t == joined_l or (len(joined_t) >= 5 and joined_l.startswith(joined_t))
                        or (len(joined_l) >= 5 and joined_t.startswith(joined_l))):
                    continue
            same_head = lw[-1] == words[-1]
            overlap = len(sw & sl)
            extra = len(sw ^ sl)
            scored.append(((not same_head, -overlap, extra, self.categories.index(c)), c))
        if scored:
            scored.sort()
            best = scored[0][0][:3]
            return [c for key, c in scored if key[:3] == best], "lemma-parts", None
        if self.embedder is None or not self.categories:
            return [], "no-match", None
        if self.max_embedded_texts is not None and self.embedded_texts >= self.max_embedded_texts:
            # bounded cost per plan: each lookup is one MiniLM pass (tens of ms on a CPU)
            return [], "no-match (embedding budget of this plan spent)", None
        self.embedded_texts += 1
        if self._label_vecs is None:
            self._label_vecs = self.embedder.encode([category_label(c) for c in self.categories])
        vec = self.embedder.encode([text.replace("_", " ")])[0]
        sims = self._label_vecs @ vec
        order = np.argsort(-sims, kind="stable")
        best = float(sims[order[0]])
        if best < self.threshold:
            return [], "no-match", best
        return [self.categories[int(order[0])]], "embedding", best

    # -- instances ----------------------------------------------------------------------------

    def resolve(self, arg: str, state: StateView | None = None, *, role: str = "any") -> Grounding:
        """Ground one argument; never raises. ``role`` in :data:`ROLES` steers instance choice."""
        if self.intended and state is not None:
            return self._resolve_intended(str(arg), state, role)
        return self._resolve(arg, state, role)

    def _resolve(self, arg: str, state: StateView | None, role: str) -> Grounding:
        raw = str(arg)
        text = normalise_text(raw)
        if not text:
            return Grounding(raw, None, "none", reason="empty argument")
        bare = str(arg).strip().lstrip("?")
        if bare in self.problem.objects and self.problem.objects[bare] != "agent.n.01":
            return Grounding(raw, bare, "instance", category=self.problem.objects[bare])
        if text in self.rooms:
            return Grounding(raw, text, "room", is_room=True)
        m = _SYNSET_REF_RE.match(text)
        if m:
            cat = f"{m.group('lemma')}.n.{int(m.group('nn')):02d}"
            if cat in self.by_category:
                k = m.group("k")
                inst = f"{cat}_{int(k)}" if k else None
                if inst in self.problem.objects:
                    return Grounding(raw, inst, "instance", category=cat)
                return self._choose(raw, [cat], "synset", state, role)
            text = m.group("lemma")
        exact = self.exact_categories(text)
        if exact:
            g = self._choose(raw, exact, "lemma", state, role)
            last = text.split("_")[-1]
            members = [i for c in exact for i in self.by_category[c]]
            as_group = bool(set(exact) & self.group_categories)
            if (singular(last) != last or as_group) and len(members) > 1:
                if role == "held" and state is not None and any(m in state.held for m in members):
                    members = [m for m in members if m in state.held]
                if as_group and role == "grab" and state is not None:
                    # the plan's "grab(plate)" again after placing one: the plates not yet placed
                    members = [m for m in members if m not in state.placed] or members
                g.group = tuple(members)
                g.how += "+plural" if singular(last) != last else "+category"
            return g
        mr = _REL_RE.match(text)
        if mr:
            g = self._resolve_relational(raw, mr, state, role)
            if g is not None:
                return g
        room, rest = self._split_room(text)
        if room is not None and rest:
            # "living_room_pad1": the room is read before the index, which counts that room's
            # pads ("living_room_pad" is no category whose first pad would do)
            g = self._resolve_indexed(raw, rest, state, role, room=room)
            if g is not None:
                return g
        g = self._resolve_indexed(raw, text, state, role)
        if g is not None:
            return g
        if room is not None and rest:
            # "bathroom_floor", "living_room_table", "kitchen_counter": the room narrows it
            cats, how, score = self.match_categories(rest)
            if cats:
                return self._choose(raw, cats, how + "+room-word", state, role, score=score,
                                    room=room)
        cats, how, score = self.match_categories(text)
        if cats:
            return self._choose(raw, cats, how, state, role, score=score)
        if score is not None:
            return Grounding(raw, None, "no-match", score=score,
                             reason=f"no category matches '{text}' (best cosine {score:.2f} "
                                    f"< {self.threshold})")
        return Grounding(raw, None, "no-match", reason=f"no category matches '{text}'")

    def _split_room(self, text: str) -> tuple[str | None, str]:
        """("bathroom", "floor") for "bathroom_floor"; (None, text) when no room is named."""
        body, k = _trailing_index(text)
        for room in sorted(self.rooms, key=len, reverse=True):
            if text.startswith(room + "_"):
                return room, text[len(room) + 1:]
            if text.endswith("_" + room) and "_in_" not in text:
                return room, text[: -len(room) - 1]
            if k and body.endswith("_" + room) and "_in_" not in body:
                # "floor_corridor2": the room is read before the index, as in "corridor_floor2"
                return room, f"{body[: -len(room) - 1]}_{k}"
        if self.intended:  # "dining_table": the table of the dining room
            return room_alias(text, self.rooms)
        return None, text

    def _indexed(self, raw: str, cats: Sequence[str], k: int, how: str,
                 score: float | None) -> Grounding | None:
        """The k-th instance of the first category that has one (``basket_1``)."""
        for cat in cats:
            inst = f"{cat}_{k}"
            if inst in self.problem.objects:
                return Grounding(raw, inst, f"{how}+index", category=cat, score=score)
        return None

    def _resolve_indexed(self, raw: str, text: str, state: StateView | None, role: str,
                         room: str | None = None) -> Grounding | None:
        mi = _INDEX_RE.match(text)
        if not mi:
            return None
        cats, how, score = self.match_categories(mi.group("base"))
        if not cats:
            return None
        k = int(mi.group("k"))
        g = (self._indexed_in_room(raw, cats, k, how, score, state, room) if room is not None
             else self._indexed(raw, cats, k, how, score))
        if g is not None:
            return g
        g = self._choose(raw, cats, how, state, role, score=score, room=room)
        g.how += "+index-missing"
        return g

    def _indexed_in_room(self, raw: str, cats: Sequence[str], k: int, how: str,
                         score: float | None, state: StateView | None,
                         room: str) -> Grounding | None:
        """``living_room_pad1``: instance k when it is in that room, else the k-th of the
        room's instances (the writer numbered the pads of the room). The room is the one the
        instance was in at the start of the plan (:attr:`initial`, set by the simulator), so
        that a name keeps meaning the same pad after a pad has left the room."""
        where = self.initial if self.initial is not None else state

        def room_of(inst: str) -> str | None:
            return where.room_of(inst) if where is not None else self.problem.rooms.get(inst)

        in_room = [i for c in cats for i in self.by_category[c] if room_of(i) == room]
        exact = self._indexed(raw, cats, k, how, score)
        if exact is not None and exact.instance in in_room:
            exact.how += "+room"
            return exact
        if 0 < k <= len(in_room):
            inst = sorted(in_room, key=_index_key)[k - 1]
            return Grounding(raw, inst, f"{how}+room-index", category=self.problem.objects[inst],
                             score=score)
        return None

    def _resolve_relational(self, raw: str, mr: re.Match, state: StateView | None,
                            role: str) -> Grounding | None:
        """``HEAD_<rel>_OTHER``; a trailing index is the head's unless OTHER has several
        instances with that index (``oatmeal_on_countertop_1`` is oatmeal 1)."""
        head, rel, other, head_index = self._relational_parts(mr)
        hcats, how, score = self.match_categories(head)
        if not hcats:
            return None
        if head_index is not None and not self.intended:
            g = self._indexed(raw, hcats, head_index, how, score)
            if g is not None:
                return self._counted_in_relation(g, hcats, head, rel, other, head_index) or g
        room, rest = self._split_room(other)
        if other in self.rooms:
            return self._choose(raw, hcats, how, state, role, score=score, room=other)
        ocats, _, _ = self.match_categories(rest if room else other)
        if not ocats and _INDEX_RE.match(other):
            ocats, _, _ = self.match_categories(_INDEX_RE.match(other).group("base"))
        others = [i for c in ocats for i in self.by_category[c]]
        mk = _INDEX_RE.match(rest if room else other)
        if mk:  # "cheese_on_table_2": only table 2 counts, when it exists
            named = [i for i in others if i.endswith(f"_{int(mk.group('k'))}")]
            others = named or others
        if head_index is not None and self.intended:
            g = self._indexed_related(raw, hcats, head_index, how, score, state,
                                      _REL_WORDS[rel], others)
            if g is not None:
                return g
        g = self._choose(raw, hcats, how, state, role, score=score,
                         relation=(_REL_WORDS[rel], others))
        if self.intended and head_index is None and singular(head.split("_")[-1]) != \
                head.split("_")[-1]:
            self._group_related(g, hcats, state, role, _REL_WORDS[rel], others)
        return g

    def _relational_parts(self, mr: re.Match) -> tuple[str, str, str, int | None]:
        """(head, rel, other, the head's index) of a ``HEAD_<rel>_OTHER`` match."""
        head, rel, other = mr.group("head"), mr.group("rel"), mr.group("other")
        head_index: int | None = None
        mo = _INDEX_RE.match(other)
        if mo and not _INDEX_RE.match(head):
            ocats_base, _, _ = self.match_categories(mo.group("base"))
            k = int(mo.group("k"))
            other_has = any(f"{c}_{k}" in self.problem.objects and len(self.by_category[c]) > 1
                            for c in ocats_base)
            if not other_has:
                head_index, other = k, mo.group("base")
        mh = _INDEX_RE.match(head)
        if mh:
            head_index, head = int(mh.group("k")), mh.group("base")
        return head, rel, other, head_index

    def _counted_in_relation(self, g: Grounding, hcats: Sequence[str], head: str, rel: str,
                             other: str, k: int) -> Grounding | None:
        """``plate_on_floor_1``, where plate 1 is on the table at the start: when the plan's
        names ``plate_on_floor_<k>`` contradict the plates' own numbers (some plate k is not on
        the floor at the start, :attr:`initial`) and count no more plates than lie there, the
        plan numbers the plates on the floor: the k-th of them. None: the index is the
        instance's own (every such name agrees with the relation, or no plan is known)."""
        if self.initial is None or not self.plan_texts or other in self.rooms:
            return None
        ocats, _, _ = self.match_categories(other)
        others = [i for c in ocats for i in self.by_category[c]]
        rels = _REL_WORDS[rel]
        related = sorted((i for c in hcats for i in self.by_category[c]
                          if any(self._related(self.initial, rels, i, o) for o in others)),
                         key=_index_key)
        if not related:
            return None
        key = (self.plan_texts, head, rel, other)
        if key not in self._plan_indices:
            found: set[int] = set()
            for text in self.plan_texts:
                mt = _REL_RE.match(text)
                if mt:
                    h2, r2, o2, k2 = self._relational_parts(mt)
                    if (h2, r2, o2) == (head, rel, other) and k2 is not None:
                        found.add(k2)
            if len(self._plan_indices) > 256:  # bounded: the keys hold a plan's texts
                self._plan_indices.clear()
            self._plan_indices[key] = found
        used = {k} | self._plan_indices[key]

        def own(j: int) -> str | None:
            return next((f"{c}_{j}" for c in hcats if f"{c}_{j}" in self.problem.objects), None)

        if all(own(j) in related for j in used) or max(used) > len(related):
            return None
        inst = related[k - 1]
        if inst == g.instance:
            return None
        return Grounding(g.arg, inst, g.how.replace("+index", "") + "+rel-count",
                         category=self.problem.objects[inst], score=g.score)

    def _group_related(self, g: Grounding, cats: Sequence[str], state: StateView | None,
                       role: str, rels: tuple[str, ...], others: list[str]) -> None:
        """``walkers_on_floor``: a plural head names every instance in that relation (held
        ones, when the step places what is in hand)."""
        members = [i for c in cats for i in self.by_category[c]]
        if state is not None and role == "held" and any(m in state.held for m in members):
            group = [m for m in members if m in state.held]
        else:
            where = self.initial if self.initial is not None else state
            group = [m for m in members if where is not None
                     and any(self._related(where, rels, m, o) for o in others)]
        if len(group) > 1:
            g.group = tuple(group)
            g.how += "+plural"

    # -- the intended reading (gala_core/evaluation/intended.py) --------------------------------

    def _resolve_intended(self, raw: str, state: StateView, role: str) -> Grounding:
        """A name that tells an instance apart keeps meaning that instance for the whole plan;
        the first time, state words, relations with an index and compound names pick it."""
        text = normalise_text(raw)
        key = name_key(raw, self.problem)
        names = getattr(state, "bound_names", None)
        if names is not None and names.get(key) in self.problem.objects:
            inst = names[key]
            return Grounding(raw, inst, "bound-name", category=self.problem.objects[inst])
        g = self._intended_name(raw, text, state, role) or self._resolve(raw, state, role)
        if (names is not None and g.instance and not g.is_room and not g.group
                and text not in self.rooms and not self.exact_categories(text)
                and not g.how.startswith(("no-match", "held-last"))):
            names[key] = g.instance  # a bare category name ("cookie") is not bound
        return g

    def _intended_name(self, raw: str, text: str, state: StateView, role: str
                       ) -> Grounding | None:
        wanted = state_filter(raw, self.problem)
        if wanted and _INDEX_RE.match(text):  # without an index: the category as a whole
            g = self._resolve_by_state(raw, text, wanted, state, role)
            if g is not None:
                return g
        if self.exact_categories(text) or _REL_RE.match(text) or self._split_room(text)[0]:
            return None
        lettered = letter_index(text)
        if lettered is not None and self.match_categories(lettered.rsplit("_", 1)[0])[0]:
            return self._resolve(lettered, state, role)
        for head, place in split_compound(text):
            mh = _INDEX_RE.match(head)
            heads = self.exact_categories(mh.group("base") if mh else head)
            movable = [c for c in heads if any(i not in self.problem.rooms
                                               for i in self.by_category[c])]
            if movable and (place in self.rooms or self.match_categories(place)[0]):
                # "sock_sofa", "gym_shoe_floor": the thing where it is
                return self._resolve_relational(raw, _REL_RE.match(f"{head}_at_{place}"),
                                                state, role)
        return None

    def _resolve_by_state(self, raw: str, text: str, wanted: tuple[str, ...],
                          state: StateView, role: str) -> Grounding | None:
        """``dusty_shoe_2``: the second of the shoes dusty at ``:init`` (None: no such one)."""
        mi = _INDEX_RE.match(text)
        cats, how, score = self.match_categories(mi.group("base"))
        init = self._init_facts()
        members = sorted((i for c in cats for i in self.by_category[c]
                          if all((p, i) in init for p in wanted)), key=_index_key)
        k = int(mi.group("k"))
        if not 0 < k <= len(members):
            return None
        inst = members[k - 1]
        return Grounding(raw, inst, how + "+state-index", category=self.problem.objects[inst],
                         score=score)

    def _indexed_related(self, raw: str, cats: Sequence[str], k: int, how: str,
                         score: float | None, state: StateView | None,
                         rels: tuple[str, ...], others: list[str]) -> Grounding | None:
        """``book_on_shelf_1``: the k-th of the books on the shelf at the start (the simulator's
        :attr:`initial` state); book k itself when that one is taken by another name."""
        g = self._indexed(raw, cats, k, how, score)
        # the plan's writer numbered the books on the shelf as they were at the start
        where = self.initial if self.initial is not None else state
        if where is None:
            return g
        related = sorted((i for c in cats for i in self.by_category[c]
                          if any(self._related(where, rels, i, o) for o in others)),
                         key=_index_key)
        if not related or k > len(related) or (g is not None and g.instance == related[k - 1]):
            return g
        inst = related[k - 1]
        taken = set(getattr(state, "bound_names", {}).values())
        if inst in taken and g is not None and g.instance in related and g.instance not in taken:
            return g  # the plan numbers these books as the scene does
        return Grounding(raw, inst, how + "+rel-index", category=self.problem.objects[inst],
                         score=score)

    def _init_facts(self) -> set[tuple[str, str]]:
        if self._init_unary is None:
            self._init_unary = {(lit.atom.predicate, lit.atom.args[0]) for lit in self.problem.init
                                if lit.positive and len(lit.atom.args) == 1}
        return self._init_unary

    def _choose(self, raw: str, cats: Sequence[str], how: str, state: StateView | None,
                role: str, *, score: float | None = None,
                relation: tuple[tuple[str, ...], list[str]] | None = None,
                room: str | None = None) -> Grounding:
        candidates = [i for c in cats for i in self.by_category[c]]
        note = ""
        if relation is not None and state is not None:
            rels, others = relation
            held_now = [i for i in candidates if i in state.held] if role == "held" else []
            if held_now:
                # "grab(oatmeal_on_countertop) ... place_inside(cabinet, oatmeal_on_countertop)":
                # the relation described the oatmeal where it was; once in hand it is the held
                # one (of several held, those the relation described at the start of the plan)
                where = self.initial if self.initial is not None else state
                then = [i for i in held_now
                        if any(self._related(where, rels, i, o) for o in others)]
                candidates, note = then or held_now, "+rel-held"
            elif sat := [i for i in candidates
                         if any(self._related(state, rels, i, o) for o in others)]:
                candidates, note = sat, "+rel"
            else:
                note = "+rel-unmet"
        elif room is not None:
            inroom = [i for i in candidates if (state.room_of(i) if state else
                                                self.problem.rooms.get(i)) == room]
            if inroom:
                candidates, note = inroom, "+room"
        if state is None:
            inst = candidates[0]
            return Grounding(raw, inst, how + note, category=self.problem.objects[inst],
                             score=score)
        order = {inst: k for k, inst in enumerate(candidates)}
        need = self._goal_need(candidates, state, role)
        held = set(state.held)
        agent_room = state.room_of(state.agent_at) if state.agent_at else None

        def key(inst: str) -> tuple:
            if role == "held":
                return (inst not in held, not state.can_reach(inst), need[inst], order[inst])
            if role == "grab":
                return (inst in held, inst in state.placed, not state.can_reach(inst),
                        need[inst], order[inst])
            if role == "target":
                return (state.agent_at != inst, not state.can_reach(inst), need[inst],
                        state.room_of(inst) != agent_room, order[inst])
            return (state.agent_at != inst, inst in state.placed, not state.can_reach(inst),
                    need[inst], order[inst])

        inst = min(candidates, key=key)
        if len(candidates) > 1:
            note += "+nearest-free" if role in ("grab", "any") else (
                "+held" if role == "held" and inst in held else "+nearest")
        return Grounding(raw, inst, how + note, category=self.problem.objects[inst], score=score)

    def _goal_need(self, candidates: Sequence[str], state: StateView, role: str
                   ) -> dict[str, int]:
        """0 for the candidates the goal still needs, 1 otherwise (all 0 without goal literals).

        Only a tie-break among instances the step's text cannot tell apart (same category, no
        index): a wanted goal literal that is false now and names the candidate (for a target of
        a relation, together with something in hand) marks it as needed; the ALFRED executor breaks the
        same ties with its goal.
        """
        if not self.goal_literals or len(candidates) < 2:
            return dict.fromkeys(candidates, 0)
        held = set(state.held)
        need: dict[str, int] = {}
        for inst in candidates:
            needed = False
            for atom, want in self.goal_literals:
                if inst not in atom.args or state.holds(atom) == want:
                    continue
                others = [a for a in atom.args if a != inst]
                if role == "target" and held and others and not any(o in held for o in others):
                    continue
                needed = True
                break
            need[inst] = 0 if needed else 1
        return need

    @staticmethod
    def _related(state: StateView, rels: tuple[str, ...], inst: str, other: str) -> bool:
        if rels == ("has",):
            return any(state.relation(r, other, inst) for r in ("ontop", "inside", "under"))
        return any(state.relation(r, inst, other) for r in rels)


def scene_categories(problem: BddlProblem) -> list[str]:
    """The categories planners may refer to (all declared ones except the agent)."""
    return [c for c in dict.fromkeys(problem.objects.values()) if c not in NON_OBJECT_CATEGORIES]


__all__ = ["Grounder", "Grounding", "normalise_text", "name_key", "singular", "scene_categories", "ROLES"]
