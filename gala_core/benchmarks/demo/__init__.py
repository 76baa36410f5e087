"""Generated households in the ActPlan-1K layout (``gala demo-data``, ``dataset.name=demo``).

``scene`` builds households and BDDL problems, ``templates`` holds the activity templates,
``planner`` finds gold plans by search over the project's simulator, ``frames`` draws the
pictures and ``generate`` writes a dataset root that the ActPlan-1K adapter reads.

Scoring: a generated household's goal is true by construction (every gold plan was searched and
re-simulated against the BDDL goal), so its Corr is the exact goal check, not the judge fitted on
ActPlan-1K's human labels (:data:`CORR_IS_GOAL`, applied by :func:`corr_from_goal`).
"""

from __future__ import annotations

#: Corr on generated households is the strict BDDL goal check (the learned judge stays
#: ActPlan-1K's): the generator's goals are exact, so there is nothing for a judge to estimate.
CORR_IS_GOAL = True


def corr_from_goal(row: dict) -> None:
    """Set an EVAL_SAMPLES row's Corr to its Goal (``judge_score`` likewise); a row that was
    not simulated (Goal null) keeps Corr null."""
    if CORR_IS_GOAL and row.get("goal") is not None:
        row["corr"] = float(row["goal"])
        row["judge_score"] = float(row["goal"])
