name: alfred
# ALFRED json_2.1.0 tree (this trimmed copy or the full release); relative to the repo root.
root: ../shared/alfred
# The paper's L = {l_goal, l_1, ..., l_m}: append the annotation's step instructions to the goal.
step_instructions: true
# Which turk annotation of a trial gives the task text (0 = the first; falls back to 0).
annotation: 0
# DBSCAN eps for this dataset's positions: metres (AI2-THOR x, y, z).
cluster_eps: 0.75
seed: 0
