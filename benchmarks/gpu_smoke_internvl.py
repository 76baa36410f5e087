"""GPU smoke benchmark of the internvl backend: one script a GPU node runs in a few minutes.

Builds a randomly initialised InternVL (``--size mid``: ~0.5B parameters, a 12-layer 1024-wide
vision tower and a 16-layer 1536-wide Qwen2 language model; nothing downloaded) with a word-level
tokenizer built locally, synthetic records with 448 x 448 frames, and trains it through the
project's own loop (``gala_core.planning.train``: the code path of ``dvc repro finetune``) in
bf16 with gradient checkpointing, then generates once. Prints the median step time, tokens/s,
MFU (model FLOPs 6 N T for the language model over every token, image tokens included, plus
6 N_v T_v for the vision tower over its patches, against the card's dense bf16 peak) and the
peak GPU memory.

    python benchmarks/gpu_smoke_internvl.py                    # GPU node (<= 10 min)
    python benchmarks/gpu_smoke_internvl.py --size tiny --steps 3   # CPU sanity check
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gala_core.planning import internvl as ivl  # noqa: E402
from gala_core.planning.train import TrainArgs, train  # noqa: E402

PEAK_BF16_TFLOPS = {"H200": 989.0, "H100": 989.0, "A100": 312.0, "L40S": 362.0, "A10": 125.0}
VERBS = ["walk_to", "grab", "place_inside", "place_on_top", "open", "close", "switch_on"]
WORDS = [f"w{i}" for i in range(3000)]


def peak_tflops(override: float | None) -> float | None:
    if override:
        return override
    if not torch.cuda.is_available():
        return None
    name = torch.cuda.get_device_name()
    return next((v for k, v in PEAK_BF16_TFLOPS.items() if k in name), None)


def synthetic_records(n: int, frames: int, prompt_words: int, plan_steps: int, root: Path,
                      image_size: int, rng: random.Random) -> list[dict]:
    from PIL import Image

    paths = []
    for i in range(max(1, frames)):
        p = root / f"frame{i}.png"
        Image.effect_noise((image_size, image_size), 64).convert("RGB").save(p)
        paths.append(p.name)
    records = []
    for i in range(n):
        words = " ".join(rng.choice(WORDS) for _ in range(prompt_words))
        plan = "\n".join(f"{rng.choice(VERBS)}({rng.choice(WORDS)}, {rng.choice(WORDS)})"
                         for _ in range(plan_steps))
        records.append({"sample_id": f"s{i}", "frames": paths[:frames],
                        "prompt": "<image>\n" * frames + words, "target": plan})
    return records


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=["mid", "tiny"], default="mid")
    ap.add_argument("--steps", type=int, default=30, help="timed optimiser steps")
    ap.add_argument("--warmup", type=int, default=3, help="untimed first steps")
    ap.add_argument("--batch", type=int, default=8, help="sequences per step (global batch)")
    ap.add_argument("--micro-batch", type=int, default=4, help="per-device micro-batch")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--prompt-words", type=int, default=800)
    ap.add_argument("--plan-steps", type=int, default=30)
    ap.add_argument("--no-gradient-checkpointing", action="store_true")
    ap.add_argument("--peak-tflops", type=float, default=None,
                    help="dense bf16 peak of the card (default: from its name)")
    a = ap.parse_args(argv)

    cuda = torch.cuda.is_available()
    device = "cuda" if cuda else "cpu"
    dtype = torch.bfloat16 if cuda else torch.float32
    rng = random.Random(0)
    torch.manual_seed(0)
    tmp = Path(tempfile.mkdtemp(prefix="gala_smoke_"))
    texts = WORDS + VERBS + ["(", ")", ","]
    tokenizer = ivl.build_word_tokenizer([" ".join(texts)])
    cfg, image_size = ivl.random_config(len(tokenizer),
                                        tokenizer.convert_tokens_to_ids("<IMG_CONTEXT>"), a.size)
    if a.size == "tiny":
        a.prompt_words, a.plan_steps = min(a.prompt_words, 40), min(a.plan_steps, 5)
    from transformers import InternVLForConditionalGeneration

    t0 = time.perf_counter()
    model = InternVLForConditionalGeneration(cfg).to(device=device, dtype=dtype)
    n_vision = sum(p.numel() for n, p in model.named_parameters() if "vision_tower" in n)
    n_total = sum(p.numel() for p in model.parameters())
    n_lm = n_total - n_vision
    print(f"model: {a.size}, {n_total / 1e6:.1f}M parameters ({n_vision / 1e6:.1f}M vision), "
          f"{device} {dtype}, built in {time.perf_counter() - t0:.1f}s", flush=True)
    opts = ivl.InternVLOptions(image_size=image_size, max_length=16384,
                               gradient_checkpointing=not a.no_gradient_checkpointing)
    planner = ivl.InternVLPlanner(model, tokenizer, opts, image_root=tmp)
    model = ivl.prepare_for_training(model, opts)
    n_records = a.batch * (a.steps + a.warmup)
    items = [planner.encode(r) for r in synthetic_records(n_records, a.frames, a.prompt_words,
                                                          a.plan_steps, tmp, image_size, rng)]
    tokens_per_seq = statistics.mean(len(it["input_ids"]) + len(it["answer"]) for it in items)
    patches_per_image = (image_size // 14) ** 2
    times: list[float] = []
    last = [time.perf_counter()]

    def on_step(step: int, loss: float) -> None:
        if cuda:
            torch.cuda.synchronize()
        now = time.perf_counter()
        dt, last[0] = now - last[0], now
        if step > a.warmup:
            times.append(dt)
        print(f"step {step}: loss {loss:.4f} ({dt:.3f}s{', warm-up' if step <= a.warmup else ''})",
              flush=True)

    if cuda:
        torch.cuda.reset_peak_memory_stats()
    args = TrainArgs(epochs=1, lr=2e-5, weight_decay=0.0, global_batch_size=a.batch,
                     per_device_batch_size=a.micro_batch, max_steps=a.steps + a.warmup,
                     mixed_precision="bf16" if cuda else "no", resume="never", warmup_ratio=0.0)
    result = train(model, items, planner.collate, planner.loss, args,
                   checkpoint_dir=tmp / "ck", live_dir=None, hash_extra={}, progress=False,
                   on_step=on_step)
    step_time = statistics.median(times) if times else float("nan")
    tokens_per_step = a.batch * tokens_per_seq
    flops_per_step = 6 * n_lm * tokens_per_step + 6 * n_vision * a.batch * a.frames * \
        patches_per_image
    peak = peak_tflops(a.peak_tflops)
    mfu = flops_per_step / step_time / (peak * 1e12) if peak else None
    t1 = time.perf_counter()
    planner.model = result["model"]
    out = planner.generate([{"sample_id": "g", "frames": [], "prompt": "w1 w2", "target": ""}],
                           max_new_tokens=32, device=device)
    gen_s = time.perf_counter() - t1
    mem = torch.cuda.max_memory_allocated() / 2**30 if cuda else None
    print(f"step time {step_time:.3f}s (median of {len(times)}), {tokens_per_step:.0f} tokens/step"
          f" ({tokens_per_seq:.0f}/sequence, {a.frames} frames), "
          f"{tokens_per_step / step_time:.0f} tokens/s, "
          f"MFU {'n/a (no peak for this device)' if mfu is None else f'{100 * mfu:.1f}%'}, "
          f"peak memory {'n/a (CPU)' if mem is None else f'{mem:.1f} GiB'}; "
          f"32-token generation {gen_s:.2f}s ({len(out[0][0].split())} words); "
          f"world {result['world_size']}, accumulation {result['gradient_accumulation']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
