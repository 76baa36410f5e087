# SFT records for Step 3 (gala_core/planning/records.py).
# G_k in the prompt: none (paper "w/o Hyper") | hypergraph (Step 1's graph, "w/o Tri-view") | refined
knowledge: refined
# Gold plan the planner learns and is scored against: gold_1 | gold_2 (keep = evaluate.reference).
target: gold_1
# Prefix the target with a hypergraph chain of thought (the areas the plan acts in).
cot: false
cot_template: "Areas: {areas}"
# Records longer than this are truncated (G_k's trailing objects first), counted in the summary.
max_context_tokens: 8192
# Visual tokens one <image> stands for (InternVL3: 256 per 448x448 tile).
image_tokens: 256
# Local tokenizer to count tokens with (e.g. the InternVL3 folder); null: word-piece estimate.
tokenizer: null
prompt_template: |-
  {images}{task}
  The scene as a hypergraph of areas, objects and their attributes (G_k):
  {knowledge}
  Write the plan, one action(object) step per line.
prompt_template_none: |-
  {images}{task}
  Write the plan, one action(object) step per line.
