"""What is specific to one benchmark, one package each (``actplan1k``, ``alfred``, ``demo``).

``registry`` dispatches by a sample's ``dataset`` column. Shared machinery (the BDDL simulator,
grounding, goals, LCS, the judge) stays in :mod:`gala_core.evaluation`.
"""
