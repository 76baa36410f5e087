"""Generated households in the ActPlan-1K layout (``gala demo-data``, ``dataset.name=demo``).

``scene`` builds households and BDDL problems, ``templates`` holds the activity templates,
``planner`` finds gold plans by search over the project's simulator, ``frames`` draws the
pictures and ``generate`` writes a dataset root that the ActPlan-1K adapter reads.
"""
