# Decoding for the predict stage (gala_core/planning/decoding.py).
max_new_tokens: 160
batch_size: 32
# > 1: also sample this many candidates and keep the one the symbolic simulator finds most
# executable on the perceived scene (objects.parquet); reported as its own row.
num_candidates: 8
temperature: 1.0
seed: 0
