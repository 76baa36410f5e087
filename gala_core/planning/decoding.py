"""Decoding and verifier-guided candidate selection for the predict stage.

Greedy decoding writes one plan per instance. With ``planner.num_candidates`` = N > 1 the planner
also samples N plans (temperature ``planner.temperature``) and keeps, among the greedy plan and
the samples, the one the project's symbolic simulator finds most executable on the scene *as
perceived*: a BDDL-like problem built from ``objects.parquet`` alone (each detected object, its
state atoms ``burnt`` / ``not open`` and relation atoms ``ontop table.n.02_1`` / ``inroom
kitchen``), with an empty goal. Neither the BDDL goal nor any gold plan is read, so the selection
is available at test time; ties go to the higher mean token log-probability, then to greedy.
"""

from __future__ import annotations

import re
from typing import Any

from gala_core.data.bddl import And, Atom, BddlProblem, Literal, instance_category

_NEGATED = re.compile(r"^not\s+(.+)$")


def perceived_problem(sample_id: str, objects: list[dict]) -> BddlProblem:
    """A goal-free problem from detected objects and their attribute / relation atoms."""
    declared: dict[str, str] = {}
    init: list[Literal] = []
    for obj in objects:
        oid = obj["object_id"]
        declared[oid] = obj.get("category") or instance_category(oid) or \
            "_".join(obj["label"].split()) + ".n.01"
    for obj in objects:
        oid = obj["object_id"]
        for attr in obj.get("attributes") or []:
            m = _NEGATED.match(attr.strip())
            positive = m is None
            words = (m.group(1) if m else attr).split()
            if not words:
                continue
            if len(words) == 1:
                init.append(Literal(Atom(words[0], (oid,)), positive))
            elif len(words) == 2:
                other = words[1]
                if words[0] != "inroom" and other not in declared:
                    cat = instance_category(other)
                    if cat is None:
                        continue
                    declared[other] = cat
                init.append(Literal(Atom(words[0], (oid, other)), positive))
    return BddlProblem(name=sample_id, domain="perceived", objects=declared, init=init,
                       goal=And(()), source=f"objects.parquet:{sample_id}")


def executability(problem: BddlProblem, plan: list[str], sim_cfg, embedder) -> float:
    """Share of the plan's steps the simulator executes on ``problem`` (0 for an empty plan)."""
    from gala_core.evaluation.grounding import Grounder
    from gala_core.evaluation.simulator import simulate

    if not plan:
        return 0.0
    grounder = Grounder(problem, embedder=embedder, threshold=sim_cfg.grounding_threshold)
    result = simulate(problem, plan, grounder=grounder, config=sim_cfg)
    return sum(result.executable) / len(result.executable)


def select_candidate(candidates: list[tuple[list[str], float]], problem: BddlProblem,
                     sim_cfg, embedder) -> tuple[int, list[float]]:
    """Index of the most executable (plan, mean log-prob) candidate, and every Exec score."""
    scores = [executability(problem, plan, sim_cfg, embedder) for plan, _ in candidates]
    best = max(range(len(candidates)), key=lambda i: (scores[i], candidates[i][1], -i))
    return best, scores


def sim_config(params: dict[str, Any]):
    """The evaluate stage's simulator settings (``evaluate.simulator`` and
    ``evaluate.grounding_threshold``), so that selection and scoring agree on the rules."""
    from gala_core.evaluation.simulator import sim_config_from

    return sim_config_from(params.get("evaluate") or {})
