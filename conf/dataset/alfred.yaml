name: alfred
# ALFRED json_2.1.0 tree (this trimmed copy or the full release); relative to the repo root.
root: ../shared/alfred
# The paper's L = {l_goal, l_1, ..., l_m}: append the annotation's step instructions to the goal.
step_instructions: true
# Which turk annotation of a trial gives the task text (0 = the first; falls back to 0).
annotation: 0
# DBSCAN eps in metres (AI2-THOR x, y, z). 0.5 chosen on train (one trial per scene): the
# largest hyperedge holds 33 % of a scene's objects, 18 % are noise; 0.75 chains whole counter runs.
cluster_eps: 0.5
seed: 0
# Retrieval baseline's query: goal = the goal sentence alone (step instructions lower its LCS and
# Corr: README, ALFRED), task = the whole task text L.
retrieval_query: goal
# TriCL epochs on ALFRED (tricl.epochs reads it): an epoch over its 2,435 train instances takes
# about 100 s on 2 shared cores, so the default 100 would take hours; 2 keeps the DAG in budget.
tricl_epochs: 2
