# Area labels from all-MiniLM-L6-v2 (offline): see gala_core/scene/areas.py for the equations.
defaults:
  - _taxonomy
  - _self_
backend: embedding
# Anchor phrase of each area for the zero-shot term ({area} is the taxonomy entry).
anchor_template: "things found in a {area}"
temperature: 0.05             # T of the zero-shot softmax over cosines
# Learn p(area | label) from this split's objects and their BDDL reference rooms
# (nearest labels); null = zero-shot only. Never val/test.
fit_split: train
neighbours: 1                 # k nearest fitted labels
neighbour_temperature: 0.05   # weights exp(cos / T_n) of those neighbours
zero_shot_weight: 0.2         # alpha: share of the zero-shot term in p(area | label)
# A member's weight in its hyperedge's mean log-probability: 1 + support_weight * s(l)
# + informative_weight * (1 - normalised entropy of p(area | l)); s(l): the share of the fit
# split's instances of l's nearest labels with their own inroom atom (furniture).
# prior_weight / support_weight / informative_weight chosen on train out of fold (5 activity
# folds, mean object-level accuracy over demo, ActPlan-1K, ALFRED: 0.836 against 0.725 for
# the previous 1.0 / 0 / 0; results/area_label.json, measure/area_label_accuracy.py)
prior_weight: 0.0             # w_prior on log p(area) of the fit split
support_weight: 8.0
informative_weight: 0.0
