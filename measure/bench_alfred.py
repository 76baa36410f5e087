"""ALFRED at full scale: prepare -> detect -> cluster on train + val, then the val gold plans.

Runs the stage functions (as ``dvc repro`` does, without DVC's own overhead) with
the ALFRED benchmark composed from conf/, in a scratch folder, and prints each time against the
issue's budget (prepare -> cluster <= 120 s; 242 val gold plans evaluated <= 30 s, LCS with
all-MiniLM-L6-v2 included, model load excluded), with the gold Exec / goal per split under
both reach settings. Usage:

    python measure/bench_alfred.py [--root ../shared/alfred] [--threads 2]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "alfred"))
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from gala_core.benchmarks.alfred.executor import gold_failures
    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.embeddings import shared_embedder
    from gala_core.evaluation.metrics import score_samples
    from gala_core.params import benchmark_params
    from gala_core.pipeline.cluster import cluster
    from gala_core.pipeline.detect import detect
    from gala_core.pipeline.prepare import prepare

    params = benchmark_params("alfred", [f"benchmarks.alfred.root={Path(args.root).resolve()}"],
                              REPO / "conf")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        times = {}
        t0 = time.perf_counter()
        prepare(params, out / "samples.parquet", out / "prepare.json", progress=False)
        times["prepare"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        detect(params, out / "samples.parquet", out / "objects.parquet",
               out / "detect_report.parquet", progress=False)
        times["detect"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        cluster(params, out / "objects.parquet", out / "hyperedges.parquet",
                out / "incidence.parquet", out / "cluster.json", progress=False)
        times["cluster"] = time.perf_counter() - t1
        times["prepare->cluster"] = time.perf_counter() - t0
        samples = read_table(out / "samples.parquet", schema.SAMPLES).to_pylist()

    embedder = shared_embedder()
    embedder.encode(["warm up"])
    val = [s for s in samples if s["split"] == "val"]
    gold = {s["sample_id"]: s["gold_1"] for s in samples}
    t0 = time.perf_counter()
    from gala_core.pipeline.evaluate import benchmark_scoring

    _, executor, eval_cfg = benchmark_scoring(params, params["evaluate"])
    score_samples(val, gold, gold, eval_cfg, embedder=embedder, progress=False,
                  executor=executor)
    times[f"evaluate {len(val)} val gold"] = time.perf_counter() - t0
    for name, budget in (("prepare->cluster", 120.0), (f"evaluate {len(val)} val gold", 30.0)):
        print(f"{name:28s} {times[name]:7.2f}s  budget {budget:5.0f}s  ratio "
              f"{times[name] / budget:.3f}")
    for name in ("prepare", "detect", "cluster"):
        print(f"  {name:26s} {times[name]:7.2f}s")

    for reach in ("anywhere", "nearby"):
        reach_params = {**params, "dataset": {**params["dataset"], "executor": {
            **params["dataset"]["executor"], "reach": reach}}}
        _, executor, eval_cfg = benchmark_scoring(reach_params, params["evaluate"])
        t0 = time.perf_counter()
        rows = score_samples(samples, gold, {}, eval_cfg, embedder=embedder, progress=False,
                             executor=executor)
        _, counts = gold_failures(samples, rows)
        print(f"reach={reach}: all {len(rows)} gold plans executed in "
              f"{time.perf_counter() - t0:.1f}s (no LCS)")
        for split, c in counts.items():
            print(f"  {split:5s} n={c['plans']:4d} exec {c['exec']:.4f} goal {c['goal']:.4f} "
                  f"(exec < 1: {c['exec_below_1']}, goal failed: {c['goal_failed']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
