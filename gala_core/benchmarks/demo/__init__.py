"""Generated households in the ActPlan-1K layout (``gala demo-data``, ``dataset.name=demo``).

``scene`` builds households and BDDL problems, ``templates`` holds the activity templates,
``planner`` finds gold plans by search over the project's simulator, ``frames`` draws the
pictures and ``generate`` writes a dataset root that the ActPlan-1K adapter reads.

Scoring: a generated household's goal is true by construction (every gold plan was searched and
re-simulated against the BDDL goal), so its Corr is the exact goal check, not the judge fitted on
ActPlan-1K's human labels (``corr="goal"`` in ``benchmark.py``).
"""
