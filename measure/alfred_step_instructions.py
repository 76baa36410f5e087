"""Decide on train alone whether the planner's L carries ALFRED's step instructions.

The paper's L is {l_goal, l_1, ..., l_m}; whether the step instructions help the tiny planner is
measured here on a held-out part of ALFRED's *train* split (valid_seen is never read): the
training records of an existing ALFRED workspace (``data/sft/train.parquet``, built with
``benchmarks.alfred.prepare.step_instructions: true``) are split by activity (every ``--every``-th activity, in
sorted order, held out, so no goal specification is on both sides), the planner is trained on
the rest with each task text (``step``: goal sentence + step instructions; ``goal``: the goal
sentence alone), and its greedy plans on the held-out part are scored by ALFRED's executor,
beside the retrieval baseline on the same text. Usage (after the ALFRED DAG ran to sft-build):

    python measure/alfred_step_instructions.py --data runs/alfred --epochs 4 \\
        --json results/alfred_step_instructions.json
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="an ALFRED workspace's artifact folder")
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "alfred"))
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--every", type=int, default=7, help="hold out every k-th activity")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--variants", nargs="*", default=["step", "goal"])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="Hydra override on top of benchmark=[alfred] (repeatable)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    torch.set_num_threads(args.threads)
    from gala_core.benchmarks.alfred.planner import goal_sentence
    from gala_core.data import schema
    from gala_core.data.io import read_table, write_table
    from gala_core.embeddings import shared_embedder
    from gala_core.evaluation.planner_rows import score_predictions
    from gala_core.params import benchmark_params
    from gala_core.pipeline.evaluate import benchmark_scoring
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.predict import predict

    data = Path(args.data)
    records = read_table(data / "sft" / "train.parquet", schema.SFT_RECORDS).to_pylist()
    if not any("\nStep 1:" in (r["task"] or "") for r in records):
        raise SystemExit(f"{data}/sft/train.parquet has no step instructions; build it with "
                         "benchmarks.alfred.prepare.step_instructions: true")
    activities = sorted({r["activity"] for r in records})
    held_acts = set(activities[::args.every])
    fit = [r for r in records if r["activity"] not in held_acts]
    held = [dict(r, split="held") for r in records if r["activity"] in held_acts]
    samples = read_table(data / "samples.parquet", schema.SAMPLES).to_pylist()
    held_ids = {r["sample_id"] for r in held}
    samples = [dict(s, split="held") for s in samples if s["sample_id"] in held_ids]

    params = benchmark_params("alfred", [f"benchmarks.alfred.root={Path(args.root).resolve()}",
                                         f"benchmarks.alfred.finetune.epochs={args.epochs}",
                                         f"benchmarks.alfred.finetune.num_threads={args.threads}",
                                         "planner.num_candidates=1", *args.set], REPO / "conf")
    embedder = shared_embedder()
    report: dict = {"overrides": args.set, "fit_records": len(fit), "held_records": len(held),
                    "held_activities": len(held_acts), "activities": len(activities),
                    "epochs": args.epochs, "variants": {}}
    cwd = os.getcwd()
    os.chdir(REPO)
    try:
        for variant in args.variants:
            def text(r, variant=variant):
                return r["task"] if variant == "step" else goal_sentence(r["task"])

            with tempfile.TemporaryDirectory() as tmp:
                d = Path(tmp)
                write_table([dict(r, task=text(r)) for r in fit], d / "sft" / "train.parquet",
                            schema.SFT_RECORDS)
                write_table([dict(r, task=text(r)) for r in held], d / "sft" / "held.parquet",
                            schema.SFT_RECORDS)
                t0 = time.perf_counter()
                stats = finetune(params, d / "sft", d / "ft", progress=False)
                predict(dict(params, dataset=dict(params["dataset"], retrieval_query="task")),
                        d / "sft", data / "objects.parquet", d / "ft" / "model", d / "pred",
                        progress=False)
                # ALFRED's own executor and goal check, as the evaluate stage scores them
                _, executor, ecfg = benchmark_scoring(params, params["evaluate"])
                metrics, _, lines = score_predictions(samples, d / "pred", ecfg,
                                                      embedder=embedder, progress=False,
                                                      executor=executor)
            cells = {row: {k: m["held"]["all"][k] for k in ("exec", "lcs", "corr", "n")}
                     for row, m in metrics.items()}
            report["variants"][variant] = {"rows": cells, "final_loss": stats["final_loss"],
                                           "seconds": round(time.perf_counter() - t0, 1)}
            print(f"== {variant}: " + "; ".join(lines), flush=True)
    finally:
        os.chdir(cwd)
    if args.json:
        from gala_core.provenance import write_results

        write_results(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
