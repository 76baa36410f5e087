# Shared by every counterfactual backend (included through each option's defaults list).
# The split the embedding scorer and the predicate-prior baseline are fitted on; never val/test.
fit_split: train
