"""GPU smoke of Table 2 with the InternVL backend: one ablation row through the real DAG, <= 10 min.

What `gala ablations run -S finetune=internvl` does on a GPU node, at a small size: a scratch
copy of the project on generated households (``--n`` instances), a randomly initialised InternVL
(``--size mid``: ~0.5B parameters; nothing downloaded) saved as the model folder
``finetune.internvl.model_path`` points to, with a word-level tokenizer built from the SFT
records, then one row (``--row``, default ``no_hyper``) x seed 0 as a queued DVC experiment:
sft-build, finetune (``accelerate launch`` with ZeRO-1 on one GPU, bf16), predict (greedy +
sampled candidates) and evaluate, as `dvc repro` runs them. Prints the finetune stage's own
tokens/s, MFU and peak GPU memory (``data/demo/metrics/finetune.json`` of the experiment) and
the row's Table 2 cells, then ``SMOKE_ABLATION {json}``; exits non-zero when a stage fails.

    python measure/gpu_smoke_ablation.py                      # one GPU, <= 10 min
    python measure/gpu_smoke_ablation.py --size tiny --cpu    # CPU check of the same path
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

from gala_core.scratch import make_scratch_project, run  # noqa: E402

RESULT_TAG = "SMOKE_ABLATION "


def build_model(dest: Path, sft_dir: Path, size: str) -> int:
    """A random InternVL and a word tokenizer over the SFT texts, saved to ``dest``; returns its
    image size."""
    import pyarrow.parquet as pq
    import torch
    from transformers import InternVLForConditionalGeneration

    from gala_core.planning import internvl as ivl

    texts = []
    for path in sorted(sft_dir.glob("*.parquet")):
        for r in pq.read_table(path, columns=["prompt", "target", "task"]).to_pylist():
            texts += [r["prompt"] or "", r["target"] or "", r["task"] or ""]
    tokenizer = ivl.build_word_tokenizer(texts)
    torch.manual_seed(0)
    cfg, image_size = ivl.random_config(len(tokenizer),
                                        tokenizer.convert_tokens_to_ids("<IMG_CONTEXT>"), size)
    model = InternVLForConditionalGeneration(cfg)
    model.save_pretrained(dest)
    tokenizer.save_pretrained(dest)
    (dest / "chat_template.jinja").write_text("{{ messages }}")
    return image_size


def one_gpu_launcher(project: Path) -> str:
    """conf/accelerate/zero1_single_node.yaml with one process (the smoke has one GPU)."""
    import yaml

    cfg = yaml.safe_load((project / "conf/accelerate/zero1_single_node.yaml").read_text())
    cfg["num_processes"] = 1
    out = project / "conf/accelerate/zero1_one_gpu.yaml"
    out.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return str(out.relative_to(project))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--row", default="no_hyper")
    ap.add_argument("--n", type=int, default=40, help="generated instances (default 40)")
    ap.add_argument("--size", choices=["mid", "tiny"], default="mid")
    ap.add_argument("--cpu", action="store_true", help="no launcher, fp32 (CPU check)")
    ap.add_argument("--dest", default="/tmp/gala-smoke-ablation")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    project = Path(args.dest) / "project"
    shutil.rmtree(project.parent, ignore_errors=True)
    project.mkdir(parents=True)
    env = make_scratch_project(project, overrides=(f"demo_data.n={args.n}",))
    dvc = [sys.executable, "-m", "dvc"]
    # the CPU stages of the workspace (generated households up to the SFT records)
    run([*dvc, "repro", "sft-build@demo"], project, env)
    model_dir = project / "models" / "random-internvl"
    image_size = build_model(model_dir, project / "data/demo/sft", args.size)
    launcher = "null" if args.cpu else one_gpu_launcher(project)
    run(["git", "add", "-A", "conf"], project, env)
    run(["git", "commit", "-qm", "smoke: one-GPU launcher"], project, env)
    overrides = [f"demo_data.n={args.n}", "finetune=internvl", f"finetune.launcher={launcher}",
                 f"finetune.internvl.model_path={model_dir}",
                 f"finetune.internvl.image_size={image_size}", "finetune.epochs=1",
                 "finetune.global_batch_size=8", "finetune.per_device_batch_size=4",
                 "finetune.save_every_steps=0", "finetune.internvl.max_length=4096",
                 f"finetune.mixed_precision={'no' if args.cpu else 'bf16'}",
                 f"finetune.num_threads={2 if args.cpu else 8}",
                 "planner.max_new_tokens=64", "planner.num_candidates=4",
                 "planner.internvl.batch_size=4", "planner.internvl.max_sequences=16"]
    cmd = [sys.executable, "-m", "gala_core.cli", "ablations", "run", "--rows", args.row,
           "--seeds", "0", "--prefix", "smoke", "--n-boot", "200"]
    for override in overrides:
        cmd += ["-S", override]
    proc = subprocess.run(cmd, cwd=project, env=env)
    if proc.returncode != 0:
        print(f"the {args.row} experiment failed ({proc.returncode}); logs: `dvc queue logs "
              f"smoke-{args.row}-s0` in {project}", file=sys.stderr)
        return 1
    import dvc.api

    rev = f"smoke-{args.row}-s0"
    stats = json.loads(dvc.api.read("data/demo/metrics/finetune.json", repo=str(project),
                                    rev=rev))
    table = json.loads((project / "data/report/table2.json").read_text())
    row = table["benchmarks"]["demo"]["greedy"][0]
    out = {"row": row["row"], "size": args.size, "device": "cpu" if args.cpu else
           _device(), "steps": stats["steps"], "tokens_per_s": stats.get("tokens_per_s"),
           "mfu_pct": stats.get("mfu_pct"), "peak_gpu_gib": stats.get("peak_gpu_gib"),
           "weights_dtype": stats.get("weights_dtype"), "finetune_s": stats.get("seconds"),
           "loss": [stats["first_loss"], stats["final_loss"]],
           "cells": {v: {m: c["mean"] for m, c in cells.items()}
                     for v, cells in row["cells"].items()},
           "wall_s": round(time.perf_counter() - t0, 1)}
    print(f"[smoke] {args.row}: {out['tokens_per_s']} tokens/s, MFU {out['mfu_pct']} % "
          f"(None: no GPU or an unlisted card), peak {out['peak_gpu_gib']} GiB, finetune "
          f"{out['finetune_s']} s, all in {out['wall_s']} s")
    print(RESULT_TAG + json.dumps(out, sort_keys=True))
    return 0


def _device() -> str:
    import torch

    return torch.cuda.get_device_name() if torch.cuda.is_available() else "cpu"


if __name__ == "__main__":
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("YOLO_OFFLINE", "true")
    sys.exit(main())
