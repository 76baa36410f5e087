name: demo
# Written by the demo-data stage (params: demo_data.n, demo_data.seed); relative to the repo root.
root: data/demo
# The generator writes activities.txt (split by activity template); the fallback split only
# applies to activities missing there.
seed: 0
fallback_split:
  train: 0.7
  val: 0.15
  test: 0.15
# Retrieval baseline's query: the whole task text (goal: ALFRED only).
retrieval_query: task
