# Decoding for the predict stage (gala_core/planning/decoding.py).
max_new_tokens: 160
batch_size: 32
# > 1: also sample this many candidates and keep the one the symbolic simulator finds most
# executable on the perceived scene (objects.parquet); reported as its own row.
num_candidates: 8
temperature: 1.0
seed: 0
# The internvl backend's own batching: at most `batch_size` records and `max_sequences`
# sequences (records x candidates) per `generate` call. InternVL3-8B in bf16 needs 16.3 GB of
# weights plus 56 KiB of KV cache per token (28 layers x 4 KV heads x 128 x 2 x bf16): a
# sequence of 8192 prompt + 512 new tokens holds 0.49 GB, so 16 sequences need ~8 GB of cache and
# ~5 GB of prefill activations, ~30 GB in all (one 80 GB GPU); 32 x 9 = 288 would need ~140 GB.
internvl:
  batch_size: 4
  max_sequences: 16
