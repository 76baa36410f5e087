"""The refined hypergraph knowledge G_k and its compact XML, the form the planner reads.

Step 1 gives each sample a labelled hypergraph: areas (hyperedges with an area label z_j),
their objects, each object's attributes with counterfactual flags. TriCL's outputs refine it
by one rule with three parameters (``tricl.knowledge``):

1. **Move.** Node i's own score is s_i = max_{j ∋ i} D(z_i, y_j), its best other area
   j* = argmax_{j ∌ i} D(z_i, y_j) (first on ties). When s_i < ``move_below`` and
   D(z_i, y_j*) >= s_i + ``move_margin``, i leaves its areas and joins j*. All moves are
   decided from the unrefined memberships at once, so their order does not matter; a node in
   no area joins its best-scoring area. D is the trained discriminator on the unmasked graph.
2. **Merge.** Two areas of a sample merge when the cosine of their hyperedge embeddings
   d_j, d_k reaches ``merge_cosine``; merging is transitive (union-find). The merged area keeps
   the label of its largest part (after moves; first on ties) and lists its parts' ids.
3. Areas left without objects are dropped.

Both the unrefined hypergraph and G_k are written by :func:`to_xml`, one element per line,
no indentation (tokens are the planner's budget). G_k also carries what TriCL learned of each
object (:func:`memberships`): ``d``, its confidence D in its own area, and ``prefers``, the area D
scores higher where there is one::

    <hypergraph sample="scene/activity/0/sample_0">
    <area id="e0" label="kitchen counter">
    <object id="cookie.n.01_1" label="cookie" d="0.91">
    <attribute>ontop table</attribute>
    <attribute counterfactual="true">burnt</attribute>
    </object>
    <object id="bowl.n.01_1" label="bowl" d="0.42" prefers="e3" />
    </area>
    </hypergraph>
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RefineRule:
    """The refinement rule's three thresholds (module docstring)."""

    move_below: float
    move_margin: float
    merge_cosine: float


SCORE_MODES = ("unmasked", "masked")


@dataclass(frozen=True, kw_only=True)
class KnowledgeParams:
    """``tricl.knowledge``: candidate values of each threshold. The rule used is the candidate
    triple with the best object-level area accuracy on the fit split (:func:`select_rule`);
    one value each fixes it."""

    move_below: list[float]
    move_margin: list[float]
    merge_cosine: list[float]
    folds: int  # activity-grouped folds of the fit split: the choice's out-of-fold estimate
    # D's scores G_k reads: unmasked (the incidence asked about is in D's input) | masked (each
    # node scored with its own incidences hidden: gala_core/tricl/masked.py)
    scores: str

    @classmethod
    def from_dict(cls, cfg: dict) -> KnowledgeParams:
        from gala_core.config import params_from
        from gala_core.errors import ConfigError

        p = params_from(cls, cfg, "tricl.knowledge")
        if p.scores not in SCORE_MODES:
            raise ConfigError(f"tricl.knowledge.scores must be one of {', '.join(SCORE_MODES)}, "
                              f"got {p.scores!r}", path="params.yaml")
        for key in ("move_below", "move_margin", "merge_cosine"):
            if not getattr(p, key):
                raise ConfigError(f"tricl.knowledge.{key} must list at least one value",
                                  path="params.yaml")
        if p.folds < 2:
            raise ConfigError(f"tricl.knowledge.folds must be >= 2, got {p.folds}",
                              path="params.yaml")
        return p

    def rules(self) -> list[RefineRule]:
        """Every candidate, in conf order (the first wins a tie: list the cautious values
        first)."""
        return [RefineRule(b, m, c) for b in self.move_below for m in self.move_margin
                for c in self.merge_cosine]


@dataclass(frozen=True)
class ObjectNode:
    object_id: str
    label: str
    attributes: tuple[tuple[str, bool], ...]  # (readable attribute, counterfactual)


@dataclass
class Area:
    area_id: str
    label: str | None
    members: list[int] = field(default_factory=list)  # object indices
    parts: list[int] = field(default_factory=list)  # the unrefined hyperedges it joins (j)


@dataclass(frozen=True)
class Refinement:
    areas: list[Area]
    n_moved: int
    n_merged: int


def _find(parent: list[int], k: int) -> int:
    while parent[k] != k:
        parent[k] = parent[parent[k]]
        k = parent[k]
    return k


def membership_matrix(n_objects: int, areas: list[Area]) -> np.ndarray:
    """(n_objects, len(areas)) bool: object i belongs to area j."""
    member = np.zeros((n_objects, len(areas)), dtype=bool)
    for j, area in enumerate(areas):
        member[area.members, j] = True
    return member


def move_targets(member: np.ndarray, scores: np.ndarray, move_below: float,
                 move_margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(objects that move, ascending; the area each joins): step 1 of the rule, every object
    at once. The comparisons are the scalar rule's: s_i < move_below in float64, and
    D(z_i, y_j*) >= s_i + move_margin in the scores' dtype (NumPy casts a Python float to the
    array's float32 there)."""
    has_other = ~member.all(axis=1)
    has_own = member.any(axis=1)
    others = np.where(member, -np.inf, scores)
    best = np.argmax(others, axis=1)  # first of equals, as argmax over the other columns
    best_score = others[np.arange(len(best)), best]
    # a row whose other scores are all -inf: the first other column, as the scalar rule takes
    floor = has_other & (best_score == -np.inf)
    best[floor] = np.argmax(~member[floor], axis=1)
    best_score = scores[np.arange(len(best)), best]
    s_own = np.where(member, scores, -np.inf).max(axis=1, initial=-np.inf).astype(np.float64)
    threshold = (s_own + move_margin).astype(np.result_type(scores.dtype, 0.0))
    with np.errstate(invalid="ignore"):  # -inf - inf of an object in no area: not read
        moves = has_other & (~has_own | ((s_own < move_below) & (best_score >= threshold)))
    moved = np.flatnonzero(moves)
    return moved, best[moved]


def hyperedge_cosine(hyperedge_emb: np.ndarray) -> np.ndarray:
    """Cosine of every pair of hyperedge embeddings d_j (step 2's input)."""
    unit = hyperedge_emb / np.maximum(np.linalg.norm(hyperedge_emb, axis=1, keepdims=True), 1e-12)
    return unit @ unit.T


def merge_groups(cosine: np.ndarray, merge_cosine: float) -> list[list[int]]:
    """The areas that merge (step 2): connected components of cosine >= ``merge_cosine``
    over the pairs j < k, each ascending, ordered by their first area (the union-find's
    root is a component's smallest index)."""
    m = len(cosine)
    parent = list(range(m))
    for j, k in zip(*np.nonzero(np.triu(cosine >= merge_cosine, 1))):
        a, b = _find(parent, int(j)), _find(parent, int(k))
        if a != b:
            parent[max(a, b)] = min(a, b)
    groups: dict[int, list[int]] = {}
    for j in range(m):
        groups.setdefault(_find(parent, j), []).append(j)
    return [groups[root] for root in sorted(groups)]


def assemble(areas: list[Area], moved: np.ndarray, targets: np.ndarray,
             groups: list[list[int]]) -> Refinement:
    """G_k from the moves (:func:`move_targets`) and the merged groups (:func:`merge_groups`):
    areas left without objects dropped (step 3)."""
    leaving = set(moved.tolist())
    members = [[i for i in a.members if i not in leaving] for a in areas]
    for i, j in zip(moved.tolist(), targets.tolist()):
        members[j].append(i)
    refined, n_merged = [], 0
    for parts in groups:
        objects = sorted({i for j in parts for i in members[j]})
        if not objects:
            continue
        nonempty = [j for j in parts if members[j]]
        n_merged += len(nonempty) - 1
        largest = max(nonempty, key=lambda j: (len(members[j]), -j))
        refined.append(Area("+".join(areas[j].area_id for j in nonempty), areas[largest].label,
                            objects, [p for j in nonempty for p in (areas[j].parts or [j])]))
    return Refinement(refined, len(moved), n_merged)


def refine(n_objects: int, areas: list[Area], scores: np.ndarray, hyperedge_emb: np.ndarray,
           p: RefineRule) -> Refinement:
    """G_k from the unrefined ``areas`` (member lists), the membership scores D (n x m) and
    the hyperedge embeddings (m x dim), by the rule of the module docstring."""
    if not areas:
        return Refinement([], 0, 0)
    moved, targets = move_targets(membership_matrix(n_objects, areas), scores, p.move_below,
                                  p.move_margin)
    return assemble(areas, moved, targets,
                    merge_groups(hyperedge_cosine(hyperedge_emb), p.merge_cosine))


def refine_all(sc: SceneKnowledge, rules: list[RefineRule]) -> list[Refinement]:
    """:func:`refine` of one scene under every rule: the moves are worked out once per
    (move_below, move_margin), the merges once per merge_cosine, the cosines once."""
    if not sc.areas:
        return [Refinement([], 0, 0) for _ in rules]
    member = membership_matrix(sc.n_objects, sc.areas)
    cosine = hyperedge_cosine(sc.hyperedge_emb)
    moves: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}
    groups: dict[float, list[list[int]]] = {}
    out = []
    for rule in rules:
        key = (rule.move_below, rule.move_margin)
        if key not in moves:
            moves[key] = move_targets(member, sc.scores, *key)
        if rule.merge_cosine not in groups:
            groups[rule.merge_cosine] = merge_groups(cosine, rule.merge_cosine)
        out.append(assemble(sc.areas, *moves[key], groups[rule.merge_cosine]))
    return out


@dataclass(frozen=True)
class Membership:
    """What D says of one object of G_k: ``own``, its best score D(z_i, y_j) over the unrefined
    hyperedges its area joins, and ``preferred`` / ``preferred_score``, the other area of G_k
    holding the object's best-scoring hyperedge where that one scores higher (else None)."""

    own: float
    preferred: str | None = None
    preferred_score: float | None = None


def memberships(n_objects: int, areas: list[Area], scores: np.ndarray) -> list[Membership | None]:
    """Per object, its :class:`Membership` in ``areas`` (G_k, whose ``parts`` index the
    columns of ``scores``: D of every object against every unrefined hyperedge), None for an
    object in no area."""
    out: list[Membership | None] = [None] * n_objects
    if not areas:
        return out
    # (objects, areas of G_k): an object's best score over the hyperedges each area joins
    area_scores = np.stack([scores[:, a.parts].max(axis=1) if a.parts else np.zeros(n_objects)
                            for a in areas], axis=1)
    for k, area in enumerate(areas):
        rows = area_scores[area.members]
        own = rows[:, k].tolist()
        if len(areas) == 1:
            for i, s in zip(area.members, own):
                out[i] = Membership(s)
            continue
        others = rows.copy()
        others[:, k] = -np.inf
        top = others.argmax(axis=1)  # the highest other area, the first of equals
        top_score = others[np.arange(len(top)), top].tolist()
        for i, s, j, t in zip(area.members, own, top.tolist(), top_score):
            out[i] = Membership(s, areas[j].area_id, t) if t > s else Membership(s)
    return out


def to_xml(sample_id: str, objects: list[ObjectNode], areas: list[Area],
           membership: list[Membership | None] | None = None) -> str:
    """Compact XML: areas -> objects -> attributes with counterfactual flags; with
    ``membership`` (G_k) each object also carries ``d`` and, where D prefers another area,
    ``prefers`` (two decimals: the prompt is the planner's budget).

    Written as strings, the characters ElementTree writes for :func:`_to_xml_etree` (its
    escapes, ``indent(space="")``, `` />`` for an empty element; a test holds the two equal):
    ElementTree took ~40 % of writing ALFRED's knowledge. A value that is not a string goes to
    ElementTree, which raises as it always did."""
    try:
        return "".join(_xml_parts(sample_id, objects, areas, membership))
    except TypeError:
        return _to_xml_etree(sample_id, objects, areas, membership)


def _cdata(text: str) -> str:
    if not isinstance(text, str):
        raise TypeError(text)
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _attr(text: str) -> str:
    return (_cdata(text).replace("\"", "&quot;").replace("\r", "&#13;").replace("\n", "&#10;")
            .replace("\t", "&#09;"))


def _xml_parts(sample_id: str, objects: list[ObjectNode], areas: list[Area],
               membership: list[Membership | None] | None):
    yield f'<hypergraph sample="{_attr(sample_id)}"'
    if not areas:
        yield " />"
        return
    yield ">\n"
    for area in areas:
        yield f'<area id="{_attr(area.area_id)}"'
        if area.label:
            yield f' label="{_attr(area.label)}"'
        if not area.members:
            yield " />\n"
            continue
        yield ">\n"
        for i in area.members:
            obj = objects[i]
            yield f'<object id="{_attr(obj.object_id)}" label="{_attr(obj.label)}"'
            m = membership[i] if membership is not None else None
            if m is not None:
                yield f' d="{_attr(f"{m.own:.2f}")}"'
                if m.preferred is not None:
                    yield f' prefers="{_attr(m.preferred)}"'
            if not obj.attributes:
                yield " />\n"
                continue
            yield ">\n"
            for text, counterfactual in obj.attributes:
                yield '<attribute counterfactual="true"' if counterfactual else "<attribute"
                yield f">{_cdata(text)}</attribute>\n" if text else " />\n"
            yield "</object>\n"
        yield "</area>\n"
    yield "</hypergraph>"


def _to_xml_etree(sample_id: str, objects: list[ObjectNode], areas: list[Area],
                  membership: list[Membership | None] | None = None) -> str:
    """:func:`to_xml` through ElementTree: the reference its strings are held to."""
    root = ET.Element("hypergraph", {"sample": sample_id})
    for area in areas:
        attrs = {"id": area.area_id}
        if area.label:
            attrs["label"] = area.label
        area_el = ET.SubElement(root, "area", attrs)
        for i in area.members:
            obj = objects[i]
            attrs = {"id": obj.object_id, "label": obj.label}
            m = membership[i] if membership is not None else None
            if m is not None:
                attrs["d"] = f"{m.own:.2f}"
                if m.preferred is not None:
                    attrs["prefers"] = m.preferred
            obj_el = ET.SubElement(area_el, "object", attrs)
            for text, counterfactual in obj.attributes:
                att = ET.SubElement(obj_el, "attribute",
                                    {"counterfactual": "true"} if counterfactual else {})
                att.text = text
    ET.indent(root, space="")
    return ET.tostring(root, encoding="unicode")


_MEMBERSHIP_ATTRS = re.compile(r' (?:d|prefers)="[^"<>]{0,200}"')


def strip_memberships(xml_text: str) -> str:
    """The G_k XML without TriCL's ``d`` / ``prefers`` attributes: what they cost in tokens."""
    return _MEMBERSHIP_ATTRS.sub("", xml_text)


# ---------------------------------------------------------------- choosing the rule on train
@dataclass
class SceneKnowledge:
    """One scene's refinement inputs and its membership truth.

    Args:
        areas: the unrefined areas (``parts=[j]``), labels from Step 1.
        scores: D of every object against every unrefined hyperedge, shape (n, m).
        hyperedge_emb: d_j, shape (m, dim).
        truth: each object's reference room from its benchmark (None: unknown).
        group: the scene's activity (folds never split one).
    """

    n_objects: int
    areas: list[Area]
    scores: np.ndarray
    hyperedge_emb: np.ndarray
    truth: list[str | None]
    group: str


def area_hits(areas: list[Area], truth: list[str | None], covers) -> tuple[int, int]:
    """(objects whose area's label covers their reference room, objects with one): the
    object-level area-label accuracy's two counts. ``covers(label, room)`` is the taxonomy's."""
    label_of: dict[int, str | None] = {}
    for area in areas:
        for i in area.members:
            label_of.setdefault(i, area.label)
    known = [(i, room) for i, room in enumerate(truth) if room is not None]
    return sum(bool(covers(label_of.get(i), room)) for i, room in known), len(known)


def _group_index(groups: list[list[int]], m: int) -> np.ndarray:
    """(m,) int: the position in ``groups`` of the merged group each unrefined area joins."""
    index = np.empty(m, dtype=np.int64)
    for g, parts in enumerate(groups):
        index[parts] = g
    return index


def _label_sources(after: np.ndarray, count: np.ndarray, group: np.ndarray, n_groups: int
                   ) -> np.ndarray:
    """(n,) the unrefined area whose label each object ends with (m: in no area), as
    :func:`assemble` labels them: the largest non-empty part (first on ties) of the first
    merged group holding the object. ``after`` (n, m): memberships after the moves; ``count``
    its column sums; ``group`` from :func:`_group_index`."""
    m = after.shape[1]
    # within each group, parts by size descending, then index: a group's first is its largest
    order = np.lexsort((np.arange(m), -count, group))
    head = np.flatnonzero(np.r_[True, group[order][1:] != group[order][:-1]])
    largest = np.full(n_groups + 1, m)
    largest[group[order][head]] = order[head]
    # groups are ordered by their first area, so an object's first group is its smallest index
    first_group = np.where(after, group[None, :], n_groups).min(axis=1, initial=n_groups)
    return largest[first_group]


def rule_hits(sc: SceneKnowledge, rules: list[RefineRule], covers) -> np.ndarray:
    """(len(rules), 2): :func:`area_hits` of the scene refined by each rule, without building
    G_k. An object's label after refinement is that of the largest part of the first refined
    area holding it (:func:`assemble`), so ``covers`` is asked once per reference room and
    area label, and each rule costs a few array operations. A scene whose areas list an
    object twice takes :func:`refine_all` and :func:`area_hits` instead."""
    n, m = sc.n_objects, len(sc.areas)
    if m == 0 or any(len(set(a.members)) != len(a.members) for a in sc.areas):
        return np.array([area_hits(r.areas, sc.truth, covers) for r in refine_all(sc, rules)],
                        dtype=float).reshape(len(rules), 2)
    known = np.flatnonzero([room is not None for room in sc.truth])
    # column j: covers(label of unrefined area j, room); column m: the object is in no area
    labels = list(dict.fromkeys(a.label for a in sc.areas))
    rooms = list(dict.fromkeys(sc.truth[i] for i in known))
    covered = np.array([[bool(covers(label, room)) for label in labels] + [bool(covers(None, room))]
                        for room in rooms], dtype=bool).reshape(len(rooms), len(labels) + 1)
    label_col = np.array([labels.index(a.label) for a in sc.areas] + [len(labels)])
    room_row = np.array([rooms.index(sc.truth[i]) for i in known], dtype=np.int64)
    table = covered[room_row][:, label_col]  # (known objects, m + 1)
    member = membership_matrix(n, sc.areas)
    cosine = hyperedge_cosine(sc.hyperedge_emb)
    moves: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}
    groups: dict[float, tuple[np.ndarray, int]] = {}
    out = np.zeros((len(rules), 2))
    for r, rule in enumerate(rules):
        key = (rule.move_below, rule.move_margin)
        if key not in moves:
            moved, targets = move_targets(member, sc.scores, *key)
            after = member.copy()
            after[moved] = False
            after[moved, targets] = True
            moves[key] = (after, after.sum(axis=0))
        if rule.merge_cosine not in groups:
            merged = merge_groups(cosine, rule.merge_cosine)
            groups[rule.merge_cosine] = (_group_index(merged, m), len(merged))
        source = _label_sources(*moves[key], *groups[rule.merge_cosine])
        out[r] = (int(table[np.arange(len(known)), source[known]].sum()), len(known))
    return out


def _accuracy(hits: np.ndarray) -> float | None:
    return round(float(hits[0] / hits[1]), 4) if hits[1] else None


def select_rule(scenes: list[SceneKnowledge], params: KnowledgeParams, covers
                ) -> tuple[RefineRule, dict]:
    """The candidate rule with the best object-level area accuracy on ``scenes`` (the fit
    split), and its report: accuracy before refinement, the out-of-fold accuracy of choosing
    this way (each activity-grouped fold refined by the rule chosen on the others), and the
    accuracy of the chosen rule on all of them."""
    from sklearn.model_selection import GroupKFold

    rules = params.rules()
    hits = np.zeros((len(scenes), len(rules), 2))
    for k, sc in enumerate(scenes):
        hits[k] = rule_hits(sc, rules, covers)
    before = np.array([area_hits(sc.areas, sc.truth, covers) for sc in scenes]).reshape(-1, 2)

    def best(rows) -> int:  # argmax returns the first of equals: conf order breaks ties
        total = hits[rows].sum(axis=0)
        return int(np.argmax(total[:, 0] / np.maximum(total[:, 1], 1)))

    groups = [sc.group for sc in scenes]
    n_folds = min(params.folds, len(set(groups)))
    oof = np.zeros(2)
    if n_folds >= 2:
        for fit, held in GroupKFold(n_splits=n_folds).split(np.zeros(len(scenes)),
                                                            groups=groups):
            oof += hits[held, best(fit)].sum(axis=0)
    chosen = best(np.arange(len(scenes))) if scenes else 0
    report = {"candidates": len(rules), "rule": vars(rules[chosen]),
              "fit": {"before": _accuracy(before.sum(axis=0)),
                      "after_oof": _accuracy(oof) if n_folds >= 2 else None,
                      "after_in_sample": _accuracy(hits[:, chosen].sum(axis=0)) if scenes
                      else None,
                      "objects": int(before.sum(axis=0)[1]), "folds": n_folds,
                      # every candidate's accuracy on the whole fit split: what refining costs
                      "by_rule": [[rule.move_below, rule.move_margin, rule.merge_cosine,
                                   _accuracy(hits[:, r].sum(axis=0))]
                                  for r, rule in enumerate(rules)] if scenes else []}}
    return rules[chosen], report


def refined_accuracy(scenes: list[SceneKnowledge], rule: RefineRule, covers) -> dict:
    """Object-level area accuracy of ``scenes`` before and after ``rule`` (a split it was not
    chosen on)."""
    before, after = np.zeros(2), np.zeros(2)
    for sc in scenes:
        before += area_hits(sc.areas, sc.truth, covers)
        refined = refine(sc.n_objects, sc.areas, sc.scores, sc.hyperedge_emb, rule).areas
        after += area_hits(refined, sc.truth, covers)
    return {"before": _accuracy(before), "after": _accuracy(after), "objects": int(before[1])}
