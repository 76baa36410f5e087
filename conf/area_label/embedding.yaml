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
prior_weight: 1.0             # w_prior on log p(area) of the fit split
# A member's weight in its hyperedge's mean log-probability: 1 + support_weight * s(l)
# + informative_weight * (1 - normalised entropy of p(area | l)); s(l): the share of the fit
# split's instances of l's nearest labels with their own inroom atom (furniture).
support_weight: 0.0
informative_weight: 0.0
