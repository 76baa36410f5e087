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
    <object id="bowl.n.01_1" label="bowl" d="0.42" prefers="e3">
    </object>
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


@dataclass(frozen=True, kw_only=True)
class KnowledgeParams:
    """``tricl.knowledge``: candidate values of each threshold. The rule used is the candidate
    triple with the best object-level area accuracy on the fit split (:func:`select_rule`);
    one value each fixes it."""

    move_below: list[float]
    move_margin: list[float]
    merge_cosine: list[float]
    folds: int  # activity-grouped folds of the fit split: the choice's out-of-fold estimate

    @classmethod
    def from_dict(cls, cfg: dict) -> KnowledgeParams:
        from gala_core.config import params_from
        from gala_core.errors import ConfigError

        p = params_from(cls, cfg, "tricl.knowledge")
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


def refine(n_objects: int, areas: list[Area], scores: np.ndarray, hyperedge_emb: np.ndarray,
           p: RefineRule) -> Refinement:
    """G_k from the unrefined ``areas`` (member lists), the membership scores D (n x m) and
    the hyperedge embeddings (m x dim), by the rule of the module docstring."""
    m = len(areas)
    if m == 0:
        return Refinement([], 0, 0)
    member = np.zeros((n_objects, m), dtype=bool)
    for j, area in enumerate(areas):
        member[area.members, j] = True
    target: dict[int, int] = {}
    for i in range(n_objects):
        own = np.flatnonzero(member[i])
        other = np.flatnonzero(~member[i])
        if len(other) == 0:
            continue
        best_other = int(other[np.argmax(scores[i, other])])
        if len(own) == 0:
            target[i] = best_other
            continue
        s_own = float(scores[i, own].max())
        if s_own < p.move_below and scores[i, best_other] >= s_own + p.move_margin:
            target[i] = best_other
    members = [[i for i in a.members if i not in target] for a in areas]
    for i, j in sorted(target.items()):
        members[j].append(i)
    # merge by embedding cosine, transitively
    unit = hyperedge_emb / np.maximum(np.linalg.norm(hyperedge_emb, axis=1, keepdims=True), 1e-12)
    cosine = unit @ unit.T
    parent = list(range(m))
    for j in range(m):
        for k in range(j + 1, m):
            if cosine[j, k] >= p.merge_cosine:
                a, b = _find(parent, j), _find(parent, k)
                if a != b:
                    parent[max(a, b)] = min(a, b)
    groups: dict[int, list[int]] = {}
    for j in range(m):
        groups.setdefault(_find(parent, j), []).append(j)
    refined, n_merged = [], 0
    for root in sorted(groups):
        parts = groups[root]
        objects = sorted({i for j in parts for i in members[j]})
        if not objects:
            continue
        nonempty = [j for j in parts if members[j]]
        n_merged += len(nonempty) - 1
        largest = max(nonempty, key=lambda j: (len(members[j]), -j))
        refined.append(Area("+".join(areas[j].area_id for j in nonempty), areas[largest].label,
                            objects, [p for j in nonempty for p in (areas[j].parts or [j])]))
    return Refinement(refined, len(target), n_merged)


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
        for i in area.members:
            own = float(area_scores[i, k])
            others = [(float(area_scores[i, j]), j) for j in range(len(areas)) if j != k]
            top = max(others, key=lambda t: (t[0], -t[1])) if others else None
            if top is not None and top[0] > own:
                out[i] = Membership(own, areas[top[1]].area_id, top[0])
            else:
                out[i] = Membership(own)
    return out


def to_xml(sample_id: str, objects: list[ObjectNode], areas: list[Area],
           membership: list[Membership | None] | None = None) -> str:
    """Compact XML: areas -> objects -> attributes with counterfactual flags; with
    ``membership`` (G_k) each object also carries ``d`` and, where D prefers another area,
    ``prefers`` (two decimals: the prompt is the planner's budget)."""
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
        for r, rule in enumerate(rules):
            refined = refine(sc.n_objects, sc.areas, sc.scores, sc.hyperedge_emb, rule).areas
            hits[k, r] = area_hits(refined, sc.truth, covers)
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
