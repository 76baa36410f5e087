"""Choose ALFRED's tiny-planner schedule on train alone: activity-grouped folds, greedy Exec /
LCS / Corr out of fold, and each candidate's training cost.

The training records of an ALFRED workspace (``<data>/sft/train.parquet``, e.g. from
``measure/bench_alfred_dag.py --out <data> --stages prepare ... sft-build``) are split into
``--folds`` folds by activity (the activities in sorted order, every ``folds``-th one to a fold,
so no goal specification is on both sides of a split). Each candidate (a set of Hydra overrides
on ``benchmark=[alfred]``) is trained on all folds but one and decodes the held-out fold
greedily; ALFRED's executor scores the plans. valid_seen is never read.

The rule, fixed before any candidate ran (``choose``): among the candidates whose out-of-fold
Exec, LCS and Corr are each no lower than the reference candidate's (the first one: today's
schedule) less ``--tolerance`` (points for Exec / Corr, a hundredth of that for LCS unless
``--lcs-tolerance`` gives the LCS its own slack), take the
one whose full-train run costs the least: its optimiser steps on the whole train split times
its CPU seconds a step measured in the folds (one thread), ties to the earlier candidate.

With ``--seeds`` each candidate is trained once per seed (``finetune.seed``) and the rule reads
the mean over the seeds of its out-of-fold figures and its CPU seconds a step: on ALFRED one
schedule's Corr moved 3.4 points between seeds 0 and 1 (results/
alfred_finetune_schedule_seed1_cdc0cb3.json), more than the rule's tolerance. ``--reuse`` takes
a run from an earlier results file when its overrides and seed are the same (a run without a
``finetune.seed`` override is seed 0, the default). Usage:

    python measure/alfred_finetune_schedule.py --data runs/alfred --seeds 0 1 2 \\
        --candidate today: --candidate e8:benchmarks.alfred.finetune.epochs=8,... \\
        --json results/alfred_finetune_schedule.json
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

# a key ALFRED sets itself is overridden as benchmarks.alfred.finetune.* (the shared finetune.*
# one is refused), any other as the shared key; the first candidate is today's schedule, the
# second the one it replaced
OWN = "benchmarks.alfred.finetune"
DEFAULT_CANDIDATES = (
    "today:",
    f"drop4x:{OWN}.tiny.dropout=0.1,{OWN}.tiny.ffn_mult=4",
    f"epochs12:{OWN}.epochs=12",
    "d96:finetune.tiny.d_model=96",
    "enc1:finetune.tiny.encoder_layers=1",
)
#: the out-of-fold figures the rule reads
METRICS = ("exec", "lcs", "corr")


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    return own.ru_utime + own.ru_stime


def parse_candidate(text: str) -> tuple[str, list[str]]:
    name, _, overrides = text.partition(":")
    if not name:
        raise SystemExit(f"--candidate {text!r}: give it as name:key=value,key=value")
    return name, [o for o in overrides.split(",") if o]


def folds_of(records: list[dict], k: int) -> list[set[str]]:
    """Activity-grouped folds: the sorted activities dealt out in turn."""
    activities = sorted({r["activity"] for r in records})
    return [set(activities[i::k]) for i in range(k)]


def choose(results: dict, tolerance: float, lcs_tolerance: float | None = None) -> str:
    """The rule of the module docstring, over ``results[name] = {"oof": ..., "cost": ...}``;
    ``lcs_tolerance`` (LCS units) replaces the LCS's hundredth of ``tolerance`` when given."""
    names = list(results)
    ref = results[names[0]]["oof"]
    lcs_slack = tolerance / 10000 if lcs_tolerance is None else lcs_tolerance
    ok = [n for n in names
          if results[n]["oof"]["exec"] >= ref["exec"] - tolerance / 100
          and results[n]["oof"]["corr"] >= ref["corr"] - tolerance / 100
          and results[n]["oof"]["lcs"] >= ref["lcs"] - lcs_slack]
    return min(ok, key=lambda n: (results[n]["cost"]["full_train_cpu_s"], names.index(n)))


def run_fold(params: dict, fit: list[dict], held: list[dict], samples: list[dict], data: Path,
             embedder) -> dict:
    from gala_core.config import section
    from gala_core.data import schema
    from gala_core.data.io import write_table
    from gala_core.evaluation.planner_rows import score_predictions
    from gala_core.pipeline.evaluate import benchmark_scoring
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.predict import predict

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_table(fit, d / "sft" / "train.parquet", schema.SFT_RECORDS)
        write_table(held, d / "sft" / "held.parquet", schema.SFT_RECORDS)
        t0, c0 = time.perf_counter(), _cpu_seconds()
        stats = finetune(params, d / "sft", d / "ft", progress=False)
        train_wall, train_cpu = time.perf_counter() - t0, _cpu_seconds() - c0
        predict(params, d / "sft", data / "objects.parquet", d / "ft" / "model", d / "pred",
                progress=False)
        _, executor, ecfg = benchmark_scoring(params, section(params, "evaluate"))
        metrics, _, _ = score_predictions(samples, d / "pred", ecfg, embedder=embedder,
                                          progress=False, executor=executor)
    cell = metrics["planner"]["held"]["all"]
    return {"exec": cell["exec"], "lcs": cell["lcs"], "corr": cell["corr"], "n": cell["n"],
            "steps": stats["steps"], "final_loss": stats["final_loss"],
            "train_wall_s": round(train_wall, 1), "train_cpu_s": round(train_cpu, 1)}


def full_train_steps(records: list[dict], params: dict) -> int:
    """Optimiser steps of a run on every train record with ``params``' schedule."""
    import math

    ft = params["finetune"]
    steps = math.ceil(len(records) / ft["global_batch_size"]) * ft["epochs"]
    return min(steps, ft["max_steps"]) if ft["max_steps"] else steps


def seed_key(overrides: list[str]) -> tuple[tuple[str, ...], int]:
    """(the overrides without ``finetune.seed``, the seed they set; 0 when they set none)."""
    seed, rest = 0, []
    for o in overrides:
        key, _, value = o.partition("=")
        if key == "finetune.seed":
            seed = int(value)
        else:
            rest.append(o)
    return tuple(rest), seed


def reusable(paths: list[str], records: list[dict], folds: int) -> dict:
    """The runs of earlier results files made on the same records and folds, by
    :func:`seed_key` (a multi-seed candidate gives one run per seed)."""
    import json

    out = {}
    for path in paths:
        earlier = json.loads(Path(path).read_text())
        if earlier["records"] != len(records) or earlier["folds"] != folds:
            raise SystemExit(f"{path}: made on {earlier['records']} records in "
                             f"{earlier['folds']} folds, not {len(records)} in {folds}")
        for cand in earlier["candidates"].values():
            runs = cand["seeds"].values() if "seeds" in cand else [cand]
            for run in runs:
                run = {**run, "git_revision": run.get("git_revision", earlier["git_revision"])}
                out[seed_key(run["overrides"])] = run
    return out


def run_candidate(label: str, overrides: list[str], args, records, folds, sample_of, data,
                  embedder) -> dict:
    """One schedule at one seed (``label`` names it in the log): every fold, its out-of-fold
    figures and its cost."""
    from gala_core.params import benchmark_params
    from gala_core.provenance import git_revision

    params = benchmark_params("alfred", [
        f"benchmarks.alfred.root={Path(args.root).resolve()}",
        f"{OWN}.num_threads={args.threads}", "planner.num_candidates=1", *overrides],
        REPO / "conf")
    cells = []
    for k, held_acts in enumerate(folds):
        fit = [r for r in records if r["activity"] not in held_acts]
        held = [dict(r, split="held") for r in records if r["activity"] in held_acts]
        held_samples = [dict(sample_of[r["sample_id"]], split="held") for r in held]
        cell = run_fold(params, fit, held, held_samples, data, embedder)
        cells.append(cell)
        print(f"== {label} fold {k}: exec {cell['exec']:.3f} lcs {cell['lcs']:.3f} "
              f"corr {cell['corr']:.3f} (n {cell['n']}); {cell['steps']} steps in "
              f"{cell['train_wall_s']}s wall, {cell['train_cpu_s']}s CPU "
              f"(load {os.getloadavg()[0]:.1f})", flush=True)
    n = sum(c["n"] for c in cells)
    oof = {m: round(sum(c[m] * c["n"] for c in cells) / n, 4) for m in METRICS}
    steps = sum(c["steps"] for c in cells)
    per_step = sum(c["train_cpu_s"] for c in cells) / steps
    full = full_train_steps(records, params)
    cost = {"full_train_steps": full, "train_cpu_s_per_step": round(per_step, 3),
            "full_train_cpu_s": round(full * per_step, 1),
            "folds_train_cpu_s": round(sum(c["train_cpu_s"] for c in cells), 1)}
    return {"overrides": overrides, "oof": oof, "cost": cost, "folds": cells,
            "git_revision": git_revision()}


def over_seeds(overrides: list[str], runs: dict[int, dict]) -> dict:
    """A candidate's entry: the mean over its seeds' runs (out of fold, CPU s a step)."""
    first = next(iter(runs.values()))
    per_step = sum(r["cost"]["train_cpu_s_per_step"] for r in runs.values()) / len(runs)
    full = first["cost"]["full_train_steps"]
    return {"overrides": overrides,
            "oof": {m: round(sum(r["oof"][m] for r in runs.values()) / len(runs), 4)
                    for m in METRICS},
            "cost": {"full_train_steps": full, "train_cpu_s_per_step": round(per_step, 3),
                     "full_train_cpu_s": round(full * per_step, 1)},
            "seeds": {str(s): r for s, r in runs.items()}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="an ALFRED workspace's artifact folder")
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "alfred"))
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--tolerance", type=float, default=1.0)
    ap.add_argument("--lcs-tolerance", type=float, default=None,
                    help="LCS units a candidate may lose (default: tolerance / 10000, i.e. "
                         "none that matters); round 7 set 0.005 beforehand: one standard error "
                         "of the difference of two 3-seed means, from today's seeds 0-2")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0],
                    help="train each candidate once per seed; the rule reads the means")
    ap.add_argument("--candidate", action="append", default=[],
                    help="name:override,override (repeatable; the first is the reference)")
    ap.add_argument("--reuse", action="append", default=[], metavar="RESULTS",
                    help="an earlier results file of this script: a run of the same overrides "
                         "and seed is taken from it (with the revision it ran at), not rerun")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.embeddings import shared_embedder

    data = Path(args.data)
    records = read_table(data / "sft" / "train.parquet", schema.SFT_RECORDS).to_pylist()
    records = [r for r in records if r["target_plan"]]
    samples = read_table(data / "samples.parquet", schema.SAMPLES).to_pylist()
    sample_of = {s["sample_id"]: s for s in samples}
    folds = folds_of(records, args.folds)
    embedder = shared_embedder()
    candidates = [parse_candidate(c) for c in (args.candidate or DEFAULT_CANDIDATES)]
    report: dict = {"records": len(records), "folds": args.folds, "threads": args.threads,
                    "tolerance": args.tolerance, "lcs_tolerance": args.lcs_tolerance,
                    "seeds": args.seeds, "fold_activities": [len(f) for f in folds],
                    "candidates": {}}
    reused = reusable(args.reuse, records, args.folds)
    cwd = os.getcwd()
    os.chdir(REPO)  # dataset.root and model paths resolve as under `dvc repro`
    try:
        for name, overrides in candidates:
            runs = {}
            for seed in args.seeds:
                run_overrides = [*overrides, f"finetune.seed={seed}"] if seed else overrides
                key = seed_key(run_overrides)
                if key in reused:
                    runs[seed] = reused[key]
                    print(f"== {name} seed {seed}: from {reused[key]['git_revision']}",
                          flush=True)
                    continue
                runs[seed] = run_candidate(f"{name} seed {seed}", run_overrides, args, records,
                                           folds, sample_of, data, embedder)
            cand = report["candidates"][name] = over_seeds(overrides, runs)
            oof, cost = cand["oof"], cand["cost"]
            print(f"== {name}: OOF exec {oof['exec']:.3f} lcs {oof['lcs']:.3f} corr "
                  f"{oof['corr']:.3f} (mean of seeds {args.seeds}); full train "
                  f"{cost['full_train_steps']} steps x {cost['train_cpu_s_per_step']} CPU s = "
                  f"{cost['full_train_cpu_s']} s", flush=True)
    finally:
        os.chdir(cwd)
    report["chosen"] = choose(report["candidates"], args.tolerance, args.lcs_tolerance)
    print(f"== chosen: {report['chosen']}")
    if args.json:
        from gala_core.provenance import write_results

        write_results(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
