"""Every DAG stage on ALFRED, timed: prepare -> ... -> evaluate with ``benchmark=[alfred]``.

Runs the stage functions in dvc.yaml's order (as ``dvc repro`` does, without DVC's own
overhead) on the ``benchmark=[alfred]`` composition of conf/ plus any ``--set`` overrides, in
``--out`` (a scratch folder by default), and prints wall and CPU seconds per stage; with
``--json`` it also writes them, and, when evaluate ran into ``--out``, the planner's val rows
(greedy and verified Exec / LCS / Corr). ``--stages`` runs a suffix or subset of the DAG on an
existing ``--out`` (the earlier stages' artifacts must be there). Usage:

    python measure/bench_alfred_dag.py [--threads 2] [--out runs/alfred] [--json t.json]
        [--set finetune.epochs=5] [--stages finetune predict evaluate]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

STAGES = ("prepare", "detect", "cluster", "area-label", "counterfactual-score", "tricl-encode",
          "sft-build", "finetune", "predict", "evaluate")


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    return own.ru_utime + own.ru_stime


def run_stage(name: str, params: dict, d: Path) -> None:
    """One stage's function with dvc.yaml's artifact paths under ``d``."""
    if name == "prepare":
        from gala_core.pipeline.prepare import prepare

        prepare(params, d / "samples.parquet", d / "metrics/prepare.json")
    elif name == "detect":
        from gala_core.pipeline.detect import detect

        detect(params, d / "samples.parquet", d / "objects.parquet", d / "detect_report.parquet")
    elif name == "cluster":
        from gala_core.pipeline.cluster import cluster

        cluster(params, d / "objects.parquet", d / "hyperedges.parquet", d / "incidence.parquet",
                d / "metrics/cluster.json")
    elif name == "area-label":
        from gala_core.pipeline.area_label import area_label

        area_label(params, d / "samples.parquet", d / "hyperedges.parquet", d / "areas.parquet",
                   d / "metrics/area_label.json")
    elif name == "counterfactual-score":
        from gala_core.pipeline.counterfactual_score import counterfactual_score

        counterfactual_score(params, d / "samples.parquet", d / "objects.parquet",
                             d / "attribute_scores.parquet", d / "metrics/counterfactual.json")
    elif name == "tricl-encode":
        from gala_core.pipeline.tricl_encode import tricl_encode

        tricl_encode(params, d / "objects.parquet", d / "hyperedges.parquet",
                     d / "incidence.parquet", d / "areas.parquet", d / "attribute_scores.parquet",
                     d / "samples.parquet", d / "tricl", d / "metrics/tricl.json")
    elif name == "sft-build":
        from gala_core.pipeline.sft_build import sft_build

        sft_build(params, d / "samples.parquet", d / "objects.parquet",
                  d / "tricl/knowledge.parquet", d / "sft")
    elif name == "finetune":
        from gala_core.pipeline.finetune import finetune

        finetune(params, d / "sft", d / "finetune", d / "metrics/finetune.json")
    elif name == "predict":
        from gala_core.pipeline.predict import predict

        predict(params, d / "sft", d / "objects.parquet", d / "finetune/model", d / "predictions")
    elif name == "evaluate":
        from gala_core.pipeline.evaluate import evaluate

        evaluate(params, d / "samples.parquet", d / "eval", predictions_dir=d / "predictions")
    else:
        raise SystemExit(f"unknown stage {name!r}; known: {', '.join(STAGES)}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "alfred"))
    ap.add_argument("--threads", type=int, default=None,
                    help="torch threads (finetune.num_threads; default: ALFRED's own setting)")
    ap.add_argument("--out", default=None, help="artifact folder (default: a scratch folder)")
    ap.add_argument("--stages", nargs="*", default=list(STAGES))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="Hydra override on top of benchmark=[alfred] (repeatable)")
    ap.add_argument("--json", default=None, help="write the timings here")
    args = ap.parse_args()

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    from gala_core.params import benchmark_params

    params = benchmark_params("alfred", [f"benchmarks.alfred.root={Path(args.root).resolve()}",
                                         *args.set], REPO / "conf")
    if args.threads:  # the stages' own thread settings follow the budget
        params["finetune"]["num_threads"] = args.threads
    threads = params["finetune"]["num_threads"]
    torch.set_num_threads(threads)
    times: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(args.out or tmp)
        d.mkdir(parents=True, exist_ok=True)
        import yaml

        (d / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        cwd = os.getcwd()
        os.chdir(REPO)  # dataset.root and model paths resolve as under `dvc repro`
        try:
            for name in args.stages:
                t0, c0 = time.perf_counter(), _cpu_seconds()
                run_stage(name, params, d)
                times[name] = {"wall_s": round(time.perf_counter() - t0, 1),
                               "cpu_s": round(_cpu_seconds() - c0, 1)}
                print(f"== {name:22s} wall {times[name]['wall_s']:8.1f}s  cpu "
                      f"{times[name]['cpu_s']:8.1f}s", flush=True)
        finally:
            os.chdir(cwd)
    total = sum(t["wall_s"] for t in times.values())
    print(f"== total                  wall {total:8.1f}s on {threads} threads "
          f"(load average {os.getloadavg()[0]:.1f})")
    if args.json:
        from gala_core.provenance import write_results

        report = {"threads": threads, "overrides": args.set, "stages": times,
                  "total_wall_s": total}
        planner = Path(args.out) / "eval" / "planner.json" if args.out else None
        if planner is not None and "evaluate" in times and planner.exists():
            from gala_core.data.io import read_json

            # the val rows evaluate wrote (greedy and verified), so a schedule's val check is
            # one results file with the run that made it
            report["val"] = {name: rows["val"]["all"] for name, rows in read_json(planner).items()
                             if name.startswith("planner") and "val" in rows}
        write_results(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
