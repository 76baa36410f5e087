# Plan sets to score: shipped ones (gold, gold_2, gpt4v, gemini) and/or predictions files
# (.parquet / .jsonl with sample_id, plan). The planner's predictions join here later.
plans: [gpt4v, gemini, gold, gold_2]
# Gold plan a predictions file is compared with for LCS: gold_1 | gold_2.
reference: gold_1
# ActPlan-1K LCS: two steps are equal when the cosine of their MiniLM embeddings >= this.
lcs_threshold: 0.8
# Grounding free-text arguments: MiniLM cosine to a BDDL category label, fallback after lemmas.
grounding_threshold: 0.6
# The "LCS >= t" baseline judge fits t on this split only.
agreement_fit_split: train
# Symbolic simulator (gala_core/simulator.py, rule table in docs/simulator.md).
simulator:
  hand_capacity: 2
  proximity: spot
  require_open: true
  clean_needs_tool: false
  slice_needs_tool: false
  max_steps: 20000
