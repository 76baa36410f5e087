"""Helper for tests/test_planning_gpu_path.py (not a test): train a tiny random InternVL for
two steps on one record with a frame and one without, under ``accelerate launch`` (each rank
gets one of them), and write each rank's view as JSON: its losses, whether its micro-batches
had a real image, the local gradient norm its vision tower received, and a checksum of the
vision weights after the steps (equal on every rank when the gradients were reduced).

    python tests/support/internvl_mixed_batch_script.py OUT_DIR [--no-dummy-image] [--bf16]
"""

import json
import sys
from pathlib import Path

import torch
from PIL import Image

from gala_core.planning import internvl as ivl
from gala_core.planning.train import train, world_and_rank
from tests.support.conf import internvl_options, train_args


def skip_deepspeed_shm_op() -> None:
    """DeepSpeed's CPU accelerator JIT-compiles a shared-memory all-reduce (a C++ op: ~80 s
    here, in every fresh CI machine) when its process group starts. This CPU stand-in of a GPU
    run does not need it: gloo reduces the same tensors, and on GPU nodes the op is not used."""
    import importlib

    try:  # by module name: `import deepspeed.comm.torch as m` gives the package's `torch` name
        backend = importlib.import_module("deepspeed.comm.torch")
    except ImportError:
        return
    backend.build_shm_op = lambda: None


if __name__ == "__main__":
    out = Path(sys.argv[1])
    skip_deepspeed_shm_op()
    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", (64, 64), (10, 200, 30)).save(out / "frame.png")
    target = "walk_to(table)\ngrab(cookie)"
    records = [{"sample_id": "with_frame", "frames": ["frame.png"], "target": target,
                "prompt": "<image>\nPut the cookie on the table."},
               {"sample_id": "text_only", "frames": [], "target": target,
                "prompt": "Put the cookie on the table."}]
    tok = ivl.build_word_tokenizer([r["prompt"] + " " + r["target"] for r in records])
    cfg, size = ivl.random_config(len(tok), tok.convert_tokens_to_ids("<IMG_CONTEXT>"))
    torch.manual_seed(0)
    from transformers import InternVLForConditionalGeneration

    model = InternVLForConditionalGeneration(cfg)
    opts = internvl_options(image_size=size, max_length=512, gradient_checkpointing=False,
                               freeze_vision=False)
    planner = ivl.InternVLPlanner(model, tok, opts, image_root=out)
    planner.feed_dummy_image = "--no-dummy-image" not in sys.argv
    items = [planner.encode(r) for r in records]
    vision = [p for n, p in model.named_parameters() if "vision_tower" in n]
    grad_norms: list[float] = []
    for p in vision:  # fires with this rank's local gradient, before DDP reduces it
        p.register_hook(lambda g: grad_norms.append(float(g.norm())) or g)
    seen_image: list[bool] = []

    def collate(batch_items):
        seen_image.append(any(it["pixel_values"] is not None for it in batch_items))
        return planner.collate(batch_items)

    args = train_args(epochs=2, lr=1e-2, global_batch_size=2, per_device_batch_size=1,
                     warmup_ratio=0.0, resume="never",
                     mixed_precision="bf16" if "--bf16" in sys.argv else "no")
    result = train(model, items, collate, planner.loss, args, checkpoint_dir=out / "ck",
                   live_dir=None, hash_extra={}, progress=False)
    acc = result["accelerator"]
    if getattr(acc.state, "deepspeed_plugin", None) is not None and \
            acc.state.deepspeed_plugin.zero_stage == 3:  # partitioned: gather to compare
        import deepspeed

        with deepspeed.zero.GatheredParameters(vision):
            checksum = float(sum(p.detach().double().sum() for p in vision))
    else:
        checksum = float(sum(p.detach().double().sum() for p in vision))
    (out / f"rank{world_and_rank(acc)[1]}.json").write_text(json.dumps(
        {"world": result["world_size"], "losses": result["losses"], "seen_image": seen_image,
         "distributed_type": str(acc.distributed_type),
         "vision_grad_calls": len(grad_norms), "vision_params": len(vision),
         # one local gradient norm per step: each backward fires one hook per vision parameter
         "vision_grad_norm_per_step": [sum(grad_norms[k:k + len(vision)])
                                       for k in range(0, len(grad_norms), len(vision))],
         "vision_checksum": checksum}))
