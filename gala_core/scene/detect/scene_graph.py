"""Scene-graph detection: one object per BDDL instance (agent, floors and rooms excluded).

Attributes are the instance's ``:init`` state predicates by BDDL name (``burnt``, ``stained``,
``open``; negated facts as ``not open``) followed by its relations as text
(``ontop table.n.02_1``, ``inroom kitchen``). Positions come from :mod:`gala_core.scene.layout`.
"""

from __future__ import annotations

from gala_core.data.bddl import NON_OBJECT_CATEGORIES, BddlProblem
from gala_core.scene.layout import LayoutParams, layout


def object_rows(sample_id: str, problem: BddlProblem, params: LayoutParams) -> list[dict]:
    positions = layout(problem, params)
    states: dict[str, list[str]] = {}
    relations: dict[str, list[str]] = {}
    for lit in problem.init:
        atom = lit.atom
        if not atom.args:
            continue
        subject = atom.args[0]
        if len(atom.args) == 1:
            states.setdefault(subject, []).append(
                atom.predicate if lit.positive else f"not {atom.predicate}")
        else:
            text = " ".join((atom.predicate if lit.positive else f"not {atom.predicate}",
                             *atom.args[1:]))
            relations.setdefault(subject, []).append(text)
    rows = []
    for obj in problem.scene_objects():
        x, y = positions[obj.name]
        rows.append({
            "sample_id": sample_id,
            "object_id": obj.name,
            "label": obj.label,
            "category": obj.category,
            "attributes": states.get(obj.name, []) + relations.get(obj.name, []),
            "frame": None,
            "bbox": None,
            "x": float(x),
            "y": float(y),
            "z": None,
            "score": 1.0,
            "backend": "scene_graph",
        })
    return rows


def activity_classes(problem: BddlProblem) -> list[str]:
    """Open-vocabulary class names for a detector: the problem's readable categories."""
    return sorted({obj.label for obj in problem.scene_objects()
                   if obj.category not in NON_OBJECT_CATEGORIES})
