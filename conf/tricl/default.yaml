# Step 2: TriCL encoder (Lee & Shin, AAAI 2023) and the refined hypergraph knowledge G_k.
# Frozen text encoder E_θ: a sentence-transformers folder; null = all-MiniLM-L6-v2 (offline).
text_model: null
texts:                      # node text c_i and hyperedge text z_j (gala_core/tricl/texts.py)
  attribute: "{attribute}"
  counterfactual_attribute: "{attribute} (counterfactual)"
  separator: ", "
  counterfactual_threshold: 0.5   # r_j >= this flags an attribute counterfactual
  hyperedge: "{area}"
  missing_area: ""                # z_j of a hyperedge without an area label
  readable_relations: true        # "ontop table.n.02_1" -> "ontop table"
views:                      # feature masks after encoding, H^(k) = M^(k) ⊙ H
  node_feature_mask: 0.2
  hyperedge_feature_mask: 0.2
  incidence_mask: 0.2
layers: 2                   # encoder layers (paper: 2)
node_skip: false            # a root weight on each node's own input in every layer (paper: none)
text_residual: false        # downstream w_i, d_j = encoder output ⊕ frozen text input (gala_core/tricl/train.py:encode)
hidden_dim: 256             # w_i, d_j width (paper: 512; 256 keeps training < 2 min on 2 CPU cores)
proj_dim: 256               # (paper: 512) projection heads g_φ, g_ψ (two-layer MLP, ELU)
losses: [n, g, m]           # ablations: [g, m] w/o L_n, [n, m] w/o L_g, [n, g] w/o L_m
tau_n: 0.07
tau_g: 0.07
tau_m: 0.07
alpha_g: 1.0                # L = L_n + α_g L_g + α_m L_m; the paper's α_g = α_m = 1
alpha_m: 1.0
epochs: 100                 # a benchmark may set its own (benchmarks.<name>.tricl; the generated households: 30)
lr: 0.0005
weight_decay: 0.0
batch_size: 64              # instance hypergraphs per mini-batch (one block-diagonal PyG Batch)
seed: 0
# Table 2's control row (`gala ablations`): true keeps the encoder at its seeded random
# initialisation, never trained, so TriCL's training is told apart from a graph encoder's features
untrained: false
num_threads: 1
train_splits: [train]       # TriCL is fit on these; every instance is encoded
# TriCL's outputs in the tiny planner's mention features: w_i and its area's d_j, each
# projected by a PCA fitted on train_splits[0] to this width (knowledge.parquet)
planner_dim: 16
# each of those PCAs fits on at most this many train rows (nodes; hyperedges), a seeded sample
# (seed tricl.seed) as the probe's cap; 0: no cap. Binds on ALFRED and large generated sets
# only (the demo's and ActPlan-1K's train nodes fit whole): the stage's memory stays bounded
planner_fit_rows: 16000
knowledge:                  # G_k refinement rule (gala_core/tricl/knowledge.py)
  # Candidates of each threshold. Every run refines with the triple of best object-level area
  # accuracy against the benchmark's membership truth on train_splits[0] (metrics/tricl.json:
  # before / after, out of fold by activity, and on the other splits); the first candidate
  # wins a tie, so the cautious values come first (move_below 0 and merge_cosine 1.01: no
  # refinement at all). One value each fixes the rule.
  move_below: [0.0, 0.5, 0.7, 0.9]    # a node whose best own-area score D is below this ...
  move_margin: [0.1, 0.0]             # ... moves to its best other area when that scores this much higher
  merge_cosine: [1.01, 0.99, 0.95, 0.9]  # areas whose embeddings d_j reach this cosine merge
  folds: 3                  # activity-grouped folds of train for the choice's out-of-fold estimate
  # D's scores that the rule and G_k's d / prefers read: unmasked (a node's own hyperedge is in
  # its input: members score ~0.9, D looks membership up) | masked (each node scored with its
  # own incidences hidden; measure/tricl_masked_d.py). unmasked until train prefers masked
  scores: unmasked
probe:                      # linear room probe (fit on train_splits[0], scored on every split)
  C: [0.01, 0.1, 1.0]       # L2 strength grid, picked by activity-grouped CV inside train
  folds: 3
  max_iter: 300
  # at most this many nodes in any probe fit (a seeded sample of train's labelled nodes, seed
  # tricl.seed; accuracies stay over every node); 0: no cap. Chosen on ALFRED's train (123,135
  # labelled nodes): the smallest cap of 2k/4k/8k/16k/32k whose activity-grouped CV accuracy
  # stays within 0.005 of the uncapped probe's (TriCL 0.9561 vs 0.9591, text 0.8575 vs
  # 0.8567; 8k: 0.9488); the uncapped fits were 70 % of tricl-encode@alfred's time. Binds on
  # ALFRED and large generated sets only (the demo's 5,618 and ActPlan-1K's nodes fit whole).
  max_fit_nodes: 16000
