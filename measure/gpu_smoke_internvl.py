"""GPU smoke benchmark of the internvl backend: one script a GPU node runs in under 10 minutes.

Builds a randomly initialised InternVL (``--size mid``: ~0.5B parameters, a 12-layer 1024-wide
vision tower and a 16-layer 1536-wide Qwen2 language model; nothing downloaded) with a word-level
tokenizer built locally and synthetic records with 448 x 448 frames, and trains it through the
project's own loop (``gala_core.planning.train``: the code path of ``dvc repro finetune``) in
three phases, each its own process:

- ``plain``: one process, no DeepSpeed: fp32 master weights with bf16 autocast (what full
  fine-tuning under DDP does);
- ``zero1``: ``accelerate launch --config_file conf/accelerate/zero1_single_node.yaml
  --num_processes 1`` (the default recipe's launcher, bf16 weights, DeepSpeed's fp32 master);
- ``zero3``: the same through ``conf/accelerate/zero3_single_node.yaml``.

Every step's first micro-batch is text-only (its records' frames dropped), so each phase runs the
dummy-image path of an image-less micro-batch, and the records mix frames with text-only ones.
Each phase prints the median step time, tokens/s, MFU (model FLOPs: 6 N T for the trained
language model over every token, image tokens included, plus 6 N_v T_v for a trained vision
tower or 2 N_v T_v for a frozen one over its patches; gradient-checkpointing recomputation not
counted; against the card's dense bf16 peak) and the peak GPU memory, then a generation of
``--gen-sequences`` sequences in one ``generate`` call (planner.internvl.max_sequences). A phase
that crashes, hangs past ``--phase-timeout`` or gives a non-finite loss fails the script.

    python measure/gpu_smoke_internvl.py                    # GPU node, 3 phases (<= 10 min)
    python measure/gpu_smoke_internvl.py --phases plain --size tiny --steps 3   # CPU check
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]

from gala_core.params import conf_section  # noqa: E402
from gala_core.planning import internvl as ivl  # noqa: E402
from gala_core.planning.train import TrainArgs, train  # noqa: E402

PHASE_CONFIGS = {"plain": None, "zero1": "conf/accelerate/zero1_single_node.yaml",
                 "zero3": "conf/accelerate/zero3_single_node.yaml"}
VERBS = ["walk_to", "grab", "place_inside", "place_on_top", "open", "close", "switch_on"]
WORDS = [f"w{i}" for i in range(3000)]
RESULT_TAG = "SMOKE_RESULT "


def synthetic_records(n: int, frames: int, prompt_words: int, plan_steps: int, root: Path,
                      image_size: int, rng: random.Random) -> list[dict]:
    """``n`` records; every 4th one text-only (no frames), the others with ``frames`` frames."""
    from PIL import Image

    paths = []
    for i in range(max(1, frames)):
        p = root / f"frame{i}.png"
        Image.effect_noise((image_size, image_size), 64).convert("RGB").save(p)
        paths.append(p.name)
    records = []
    for i in range(n):
        task = " ".join(rng.choice(WORDS) for _ in range(prompt_words // 4))
        knowledge = " ".join(rng.choice(WORDS) for _ in range(prompt_words - prompt_words // 4))
        plan = "\n".join(f"{rng.choice(VERBS)}({rng.choice(WORDS)}, {rng.choice(WORDS)})"
                         for _ in range(plan_steps))
        k = 0 if i % 4 == 3 else frames
        records.append({"sample_id": f"s{i}", "frames": paths[:k], "task": task,
                        "knowledge_xml": knowledge,
                        "prompt": "<image>\n" * k + task + "\n" + knowledge, "target": plan})
    return records


def run_phase(a: argparse.Namespace, phase: str) -> dict:
    """Train and generate in this process (launched by accelerate for the DeepSpeed phases)."""
    from transformers import InternVLForConditionalGeneration

    cuda = torch.cuda.is_available()
    device = "cuda" if cuda else "cpu"
    deepspeed = os.environ.get("ACCELERATE_USE_DEEPSPEED", "").lower() == "true"
    mixed = "bf16" if cuda else "no"
    dtype = ivl.weights_dtype("full", mixed, deepspeed)
    rng = random.Random(0)
    torch.manual_seed(0)
    tmp = Path(tempfile.mkdtemp(prefix=f"gala_smoke_{phase}_"))
    tokenizer = ivl.build_word_tokenizer([" ".join(WORDS + VERBS + ["(", ")", ","])])
    cfg, image_size = ivl.random_config(len(tokenizer),
                                        tokenizer.convert_tokens_to_ids("<IMG_CONTEXT>"), a.size)
    if a.size == "tiny":
        a.prompt_words, a.plan_steps = min(a.prompt_words, 40), min(a.plan_steps, 5)
    t0 = time.perf_counter()
    model = InternVLForConditionalGeneration(cfg).to(dtype=dtype)
    if not deepspeed:
        model = model.to(device)
    n_vision = sum(p.numel() for n, p in model.named_parameters() if "vision_tower" in n)
    n_total = sum(p.numel() for p in model.parameters())
    n_lm = n_total - n_vision
    build_s = time.perf_counter() - t0
    opts = replace(ivl.InternVLOptions.from_params(
        conf_section("finetune.internvl", ["finetune=internvl"])), image_size=image_size,
        max_length=16384, gradient_checkpointing=not a.no_gradient_checkpointing,
        freeze_vision=a.freeze_vision)
    planner = ivl.InternVLPlanner(model, tokenizer, opts, image_root=tmp)
    model = ivl.prepare_for_training(model, opts)
    n_records = a.batch * (a.steps + a.warmup)
    records = synthetic_records(n_records, a.frames, a.prompt_words, a.plan_steps, tmp,
                                image_size, rng)
    items = [planner.encode(r) for r in records]
    text_only = [planner.encode({**r, "frames": [], "prompt": r["prompt"].replace(
        "<image>\n", "")}) for r in records]
    by_id = {it["sample_id"]: k for k, it in enumerate(items)}
    tokens_per_seq = statistics.mean(len(it["input_ids"]) + len(it["answer"]) for it in items)
    images_per_seq = statistics.mean(1 if it["pixel_values"] is None else
                                     it["pixel_values"].shape[0] for it in items)
    patches_per_image = (image_size // 14) ** 2
    calls = [0]
    accum_seen = [1]

    def collate(batch_items: list[dict]) -> dict:
        # the first micro-batch of every step is text-only: the dummy-image path runs
        first = calls[0] % accum_seen[0] == 0
        calls[0] += 1
        if first:
            batch_items = [text_only[by_id[it["sample_id"]]] for it in batch_items]
        return planner.collate(batch_items)

    times: list[float] = []
    losses: list[float] = []
    last = [time.perf_counter()]

    def on_step(step: int, loss: float) -> None:
        if cuda:
            torch.cuda.synchronize()
        now = time.perf_counter()
        dt, last[0] = now - last[0], now
        losses.append(loss)
        if step > a.warmup:
            times.append(dt)
        print(f"[{phase}] step {step}: loss {loss:.4f} ({dt:.3f}s"
              f"{', warm-up' if step <= a.warmup else ''})", flush=True)

    args = replace(TrainArgs.from_params(conf_section("finetune", ["finetune=internvl"])),
                   epochs=1, lr=2e-5, weight_decay=0.0, global_batch_size=a.batch,
                   per_device_batch_size=a.micro_batch, max_steps=a.steps + a.warmup,
                   mixed_precision=mixed, resume="never", warmup_ratio=0.0, save_every_steps=0)
    from gala_core.planning.train import batch_layout

    accum_seen[0] = batch_layout(args, int(os.environ.get("WORLD_SIZE", "1")))[1]
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    result = train(model, items, collate, planner.loss, args, checkpoint_dir=tmp / "ck",
                   live_dir=None, hash_extra={}, progress=False, on_step=on_step)
    train_mem = torch.cuda.max_memory_allocated() / 2**30 if cuda else None
    step_time = statistics.median(times) if times else float("nan")
    tokens_per_step = a.batch * tokens_per_seq
    flops_per_step = ivl.training_flops(n_lm, n_vision, tokens_per_step,
                                        a.batch * images_per_seq * patches_per_image,
                                        a.freeze_vision)
    peak = ivl.peak_bf16_tflops(a.peak_tflops)
    mfu = flops_per_step / step_time / (peak * 1e12) if peak else None
    # generation: one call of gen_sequences sequences (the predict stage's chunk)
    gen_s = gen_mem = None
    if not deepspeed:  # a DeepSpeed-wrapped model is partitioned; generate on the plain phase
        if cuda:
            torch.cuda.reset_peak_memory_stats()
        planner.model = result["model"]
        if cuda:  # predict runs bf16 weights
            planner.model.to(torch.bfloat16)
            planner.vision_dtype = torch.bfloat16
        t1 = time.perf_counter()
        out = planner.generate([{**records[0], "target": ""}], max_new_tokens=a.gen_tokens,
                               do_sample=True, num_return_sequences=a.gen_sequences,
                               device=device, seed=0)
        gen_s = time.perf_counter() - t1
        gen_mem = torch.cuda.max_memory_allocated() / 2**30 if cuda else None
        assert len(out[0]) == a.gen_sequences
    return {"phase": phase, "ok": all(math.isfinite(x) for x in losses) and bool(losses),
            "device": torch.cuda.get_device_name() if cuda else "cpu",
            "parameters_m": round(n_total / 1e6, 1), "vision_m": round(n_vision / 1e6, 1),
            "weights_dtype": str(dtype).removeprefix("torch."), "build_s": round(build_s, 1),
            "step_s": round(step_time, 4), "tokens_per_step": round(tokens_per_step),
            "tokens_per_s": round(tokens_per_step / step_time) if step_time else None,
            "mfu_pct": None if mfu is None else round(100 * mfu, 1),
            "peak_train_gib": None if train_mem is None else round(train_mem, 2),
            "gen_s": None if gen_s is None else round(gen_s, 2),
            "gen_peak_gib": None if gen_mem is None else round(gen_mem, 2),
            "first_loss": losses[0] if losses else None, "last_loss": losses[-1] if losses
            else None, "world": result["world_size"], "accumulation":
            result["gradient_accumulation"],
            "text_only_micro_batches": math.ceil(calls[0] / accum_seen[0])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=["mid", "tiny"], default="mid")
    ap.add_argument("--phases", default="plain,zero1,zero3",
                    help="comma-separated: plain, zero1, zero3")
    ap.add_argument("--steps", type=int, default=20, help="timed optimiser steps per phase")
    ap.add_argument("--warmup", type=int, default=3, help="untimed first steps")
    ap.add_argument("--batch", type=int, default=8, help="sequences per step (global batch)")
    ap.add_argument("--micro-batch", type=int, default=4, help="per-device micro-batch")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--prompt-words", type=int, default=800)
    ap.add_argument("--plan-steps", type=int, default=30)
    ap.add_argument("--freeze-vision", action=argparse.BooleanOptionalAction, default=True,
                    help="as the recipe (finetune.internvl.freeze_vision)")
    ap.add_argument("--gen-sequences", type=int, default=16,
                    help="sequences in one generate call (planner.internvl.max_sequences)")
    ap.add_argument("--gen-tokens", type=int, default=64)
    ap.add_argument("--no-gradient-checkpointing", action="store_true")
    ap.add_argument("--peak-tflops", type=float, default=None,
                    help="dense bf16 peak of the card (default: from its name)")
    ap.add_argument("--phase-timeout", type=int, default=200,
                    help="seconds per phase (3 phases stay under 10 minutes)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)

    if a.child:  # one phase, in this process
        res = run_phase(a, a.child)
        if int(os.environ.get("RANK", "0")) == 0:
            print(RESULT_TAG + json.dumps(res), flush=True)
        return 0 if res["ok"] else 1

    phases = [p.strip() for p in a.phases.split(",") if p.strip()]
    unknown = sorted(set(phases) - set(PHASE_CONFIGS))
    if unknown:
        ap.error(f"unknown phases {unknown}; choose from {sorted(PHASE_CONFIGS)}")
    passthrough = list(argv if argv is not None else sys.argv[1:])
    while "--phases" in passthrough:  # the children get every option but the phase list
        k = passthrough.index("--phases")
        del passthrough[k:k + 2]
    passthrough = [x for x in passthrough if not x.startswith("--phases=")]
    results, failed = [], []
    t_all = time.perf_counter()
    for phase in phases:
        config = PHASE_CONFIGS[phase]
        if config and not torch.cuda.is_available():
            print(f"[{phase}] skipped: DeepSpeed phases need a GPU", flush=True)
            continue
        script = [str(Path(__file__).resolve()), *passthrough, "--child", phase]
        cmd = [sys.executable, *script] if config is None else [
            sys.executable, "-m", "accelerate.commands.launch", "--config_file",
            str(REPO / config), "--num_processes", "1", "--main_process_port", "29611", *script]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True,
                                  timeout=a.phase_timeout)
            out, rc = proc.stdout + proc.stderr, proc.returncode
        except subprocess.TimeoutExpired as exc:
            out = (exc.stdout or b"").decode() if isinstance(exc.stdout, bytes) else \
                (exc.stdout or "")
            rc = "timeout"
        res = next((json.loads(line[len(RESULT_TAG):]) for line in out.splitlines()
                    if line.startswith(RESULT_TAG)), None)
        took = time.perf_counter() - t0
        if rc != 0 or res is None or not res["ok"]:
            failed.append(phase)
            print(f"[{phase}] FAILED (exit {rc}, {took:.0f}s); last output:\n{out[-4000:]}",
                  flush=True)
            continue
        res["wall_s"] = round(took, 1)
        results.append(res)
        print(f"[{phase}] {json.dumps(res)}", flush=True)
    print("\nphase  | weights | step s | tokens/s | MFU % | peak train GiB | generate "
          f"{a.gen_sequences} seq s / peak GiB | loss first -> last | wall s")
    for r in results:
        print(f"{r['phase']:6} | {r['weights_dtype']:7} | {r['step_s']:.3f} | "
              f"{r['tokens_per_s']} | {r['mfu_pct']} | {r['peak_train_gib']} | "
              f"{r['gen_s']} / {r['gen_peak_gib']} | {r['first_loss']:.3f} -> "
              f"{r['last_loss']:.3f} | {r['wall_s']}")
    print(f"total {time.perf_counter() - t_all:.0f}s; failed phases: {failed or 'none'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
