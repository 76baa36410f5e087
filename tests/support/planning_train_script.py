"""Helper for tests/test_planning_accelerate.py (not a test): train the tiny planner on a
synthetic set and write the per-step losses as JSON. Run alone or under `accelerate launch`."""

import json
import sys

import torch

from gala_core.planning import tiny
from gala_core.planning.train import train
from tests.support.conf import tiny_config, train_args
from tests.test_planning import records

if __name__ == "__main__":
    out, ckpt, max_steps, save_every = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    data = tiny.featurise(records(16), cfg, tiny.HashedText())
    args = train_args(epochs=10, lr=3e-3, global_batch_size=8, per_device_batch_size=8,
                     warmup_ratio=0.0, max_steps=max_steps, save_every_steps=save_every)
    result = train(tiny.TinyPlanner(cfg), data, tiny.collate, lambda m, b: m(b), args,
                   checkpoint_dir=ckpt, live_dir=None, hash_extra={}, progress=False)
    if result["accelerator"].is_main_process:
        with open(out, "w") as f:
            json.dump({"losses": result["losses"], "world": result["world_size"],
                       "accum": result["gradient_accumulation"],
                       "per_device": result["per_device_batch_size"]}, f)
