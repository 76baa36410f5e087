name: actplan1k
# ActPlan-1K root (either public layout); relative to the repo root, or absolute.
root: ../shared/actplan1k
# Seed of the activity-level fallback split for activities missing from activities.txt.
seed: 0
fallback_split:
  train: 0.7
  val: 0.15
  test: 0.15
# Retrieval baseline's query: the whole task text (goal: ALFRED only).
retrieval_query: task
