# Pictures of Step 1's hypergraph (gala_core/scene/render.py): data/render/*.png + index.html.
max_samples: 24     # at most this many samples, evenly spread over the sorted sample ids
cf_threshold: 0.5   # an attribute with counterfactual score r >= this is flagged in red
dpi: 90
# figure.png (the README's picture): drawn with random.Random(figure_seed) from the sorted ids
# of figure_split's counterfactual instances, a rule instead of a hand-picked sample
figure_split: val
figure_seed: 0
