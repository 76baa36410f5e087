"""Retrieval baseline: copy the training plan whose task text embeds nearest.

For each instance to plan, the task description (or the part of it the benchmark names, e.g.
ALFRED's goal sentence: ``benchmarks.<name>.retrieval_query``) is embedded with all-MiniLM-L6-v2 (the
project's offline model) and the gold plan of the training instance with the highest cosine is
copied verbatim. It uses everything the planner is trained on (train task texts and gold plans)
and nothing of the scene, so the gap to the planner measures what grounding in the perceived
scene and G_k adds.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def nearest_plans(train: list[dict], queries: list[dict], embedder, plan_column: str,
                  text: Callable[[str], str] | None = None) -> list[dict]:
    """One row per query: ``sample_id``, ``plan`` (copied), ``source_id`` and ``cosine``.

    Args:
        train: records with ``task`` and ``plan_column`` (the pool; rows without a plan skipped).
        queries: records with ``sample_id`` and ``task``.
        text (callable, optional): what of a ``task`` text is embedded, for the pool and the
            queries alike (e.g. ALFRED's goal sentence without the step instructions).
            (default: :obj:`None`, the whole task text)
    """
    pool = [t for t in train if t[plan_column]]
    if not pool or not queries:
        return [{"sample_id": q["sample_id"], "plan": [], "source_id": None, "cosine": None}
                for q in queries]
    text = text or (lambda task: task)
    pool_vecs = embedder.encode([text(t["task"] or "") for t in pool])
    query_vecs = embedder.encode([text(q["task"] or "") for q in queries])
    sims = query_vecs @ pool_vecs.T
    best = np.argmax(sims, axis=1)  # ties: the first training instance in sample_id order
    return [{"sample_id": q["sample_id"], "plan": list(pool[b][plan_column]),
             "source_id": pool[b]["sample_id"], "cosine": float(sims[i, b])}
            for i, (q, b) in enumerate(zip(queries, best))]
