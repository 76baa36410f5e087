# Pictures of Step 1's hypergraph (gala_core/scene/render.py): data/render/*.png + index.html.
max_samples: 24     # at most this many samples, evenly spread over the sorted sample ids
cf_threshold: 0.5   # an attribute with counterfactual score r >= this is flagged in red
dpi: 90
