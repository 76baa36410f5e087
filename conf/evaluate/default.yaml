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
# Symbolic simulator (gala_core/evaluation/simulator.py, rule table in docs/simulator.md).
simulator:
  hand_capacity: null          # objects in hand at once; null = unbounded
  proximity: spot              # reach: spot (same furniture / floor) | room | any
  require_open: true           # closed containers block grab from / place inside
  closed_default: explicit     # closed at start: explicit (BDDL says not open) | openable
  strict_affordances: false    # open/close/switch only on things that afford it
  undeclared_scene_objects: true  # open(door), place on a counter the BDDL omits: no effect
  implicit_grab: true          # placing a reachable, movable object not in hand picks it up
  clean_needs_tool: false
  slice_needs_tool: false
  max_steps: 20000
# ALFRED executor (gala_core/evaluation/alfred.py); on ALFRED, corr is the task type's goal.
alfred:
  reach: anywhere        # objects pickable from anywhere | nearby (within reach_radius)
  reach_radius: 1.5      # metres: AI2-THOR's interaction distance
  implicit_open: true    # high-level actions open / close receptacles (ALFRED); false: ALFWorld
  check_affordances: true
