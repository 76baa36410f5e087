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
no indentation (tokens are the planner's budget)::

    <hypergraph sample="scene/activity/0/sample_0">
    <area id="e0" label="kitchen counter">
    <object id="cookie.n.01_1" label="cookie">
    <attribute>ontop table</attribute>
    <attribute counterfactual="true">burnt</attribute>
    </object>
    </area>
    </hypergraph>
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, kw_only=True)
class KnowledgeParams:
    move_below: float
    move_margin: float
    merge_cosine: float

    @classmethod
    def from_dict(cls, cfg: dict) -> KnowledgeParams:
        from gala_core.config import params_from

        return params_from(cls, cfg, "tricl.knowledge")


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
           p: KnowledgeParams) -> Refinement:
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
                            objects))
    return Refinement(refined, len(target), n_merged)


def to_xml(sample_id: str, objects: list[ObjectNode], areas: list[Area]) -> str:
    """Compact XML: areas -> objects -> attributes with counterfactual flags."""
    root = ET.Element("hypergraph", {"sample": sample_id})
    for area in areas:
        attrs = {"id": area.area_id}
        if area.label:
            attrs["label"] = area.label
        area_el = ET.SubElement(root, "area", attrs)
        for i in area.members:
            obj = objects[i]
            obj_el = ET.SubElement(area_el, "object", {"id": obj.object_id, "label": obj.label})
            for text, counterfactual in obj.attributes:
                att = ET.SubElement(obj_el, "attribute",
                                    {"counterfactual": "true"} if counterfactual else {})
                att.text = text
    ET.indent(root, space="")
    return ET.tostring(root, encoding="unicode")
