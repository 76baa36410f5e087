"""Choose a planner option on ActPlan-1K train, out of fold: the TriCL block's scaling or joint training.

Each ``--choice`` is a fixed set of candidates, each a list of Hydra overrides, and a rule
written down before any figure:

- ``tricl_norm`` (``finetune.tiny.tricl_norm``): the TriCL block of each mention (16 PCA
  components of w_i, 16 of d_j, D's 3) joins ~1,170 text and flag columns in one Linear; its
  columns spread 0.006-0.065 and an untrained D is nearly constant, so unscaled the planner can
  barely use it. Candidates ``none``, ``standardise`` (per column, statistics of the training
  mentions) and ``layernorm`` (its own LayerNorm). Rule: the highest out-of-fold Exec (mean over
  seeds), then LCS; a tie keeps the earlier candidate.
- ``joint`` (``finetune.joint.enabled``): ``separate`` (the planner reads tricl-encode's fixed
  outputs) or ``joint`` (L = L_plan + 0.5 L_TriCL, the encoder trained with the planner from
  tricl-encode's checkpoint; predict encodes with it). Joint costs an encoder forward and
  backward pass per step, so the rule asks more of it: ``joint`` only when its Exec gain over
  ``separate`` has a 95 % interval above 0; else ``separate``.

Each candidate is measured out of fold on *train* alone (val is never read): train's SFT
records of an ActPlan-1K workspace (``data/actplan1k/sft/train.parquet``, built by the DAG
with its default, inductive TriCL) are split into ``--folds`` folds grouped by activity
(sklearn's GroupKFold: no activity on both sides); per fold the planner trains on the other
folds through the finetune stage function, predicts the held-out fold through the predict
stage function (greedy) and the benchmark's evaluation scores it. Every held-out instance is
scored once per candidate and seed, so the figures are out-of-fold means over all of train;
each candidate's difference from the first has a two-level paired bootstrap interval (seeds and
instances resampled). Usage (after ``dvc repro sft-build@actplan1k`` in a workspace):

    python measure/planner_choice.py --choice tricl_norm --data /path/to/project/data/actplan1k \\
        --seeds 0 1 2 --json results/tricl_block_norm.json
    python measure/planner_choice.py --choice joint --data /path/to/project/data/actplan1k \\
        --seeds 0 1 2 --json results/joint_default.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
METRICS = ("exec", "lcs", "corr")


def folds_by_activity(records: list[dict], k: int) -> list[set[str]]:
    """``k`` sets of held-out sample ids, grouped by activity (GroupKFold: deterministic)."""
    from sklearn.model_selection import GroupKFold

    groups = [r["activity"] for r in records]
    return [{records[i]["sample_id"] for i in held}
            for _, held in GroupKFold(n_splits=k).split(records, groups=groups)]


def pooled(rows: list[dict]) -> dict:
    """Mean Exec / Corr (%) and LCS over the scored (not excluded, non-null) instances."""
    import numpy as np

    out = {"n": len(rows)}
    for m in METRICS:
        values = [r[m] for r in rows if r.get(m) is not None]
        scale = 1.0 if m == "lcs" else 100.0
        out[m] = round(float(np.mean(values)) * scale, 3 if m == "lcs" else 2) if values else None
    return out


def run_fold(args, overrides: list[str], seed: int, fit: list[dict], held: list[dict],
             held_samples: list[dict], data: Path, embedder) -> dict[str, dict]:
    """Train the planner on ``fit`` under a candidate's ``overrides`` through the finetune
    stage function, predict ``held`` (greedy) and score it: ``{sample_id: its scores}``."""
    from gala_core.data import schema
    from gala_core.data.io import write_table
    from gala_core.evaluation.planner_rows import score_predictions
    from gala_core.params import benchmark_params
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.predict import predict
    from gala_core.tricl.instances import input_paths

    params = benchmark_params("actplan1k", [
        f"benchmarks.actplan1k.root={Path(args.root).resolve()}",
        *overrides, f"finetune.seed={seed}", f"planner.seed={seed}",
        f"finetune.num_threads={args.threads}", "planner.num_candidates=1",
        *([f"finetune.epochs={args.epochs}"] if args.epochs else [])],
        REPO / "conf")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_table(fit, d / "sft" / "train.parquet", schema.SFT_RECORDS)
        write_table(held, d / "sft" / "held.parquet", schema.SFT_RECORDS)
        # Step 1's graphs and TriCL's checkpoint: read only under finetune.joint.enabled
        graphs = input_paths(data)  # Step 1's artifacts, for joint training and predict
        finetune(params, d / "sft", d / "ft", progress=False, graphs=graphs,
                 tricl_checkpoint=data / "tricl" / "encoder.pt")
        predict(params, d / "sft", data / "objects.parquet", d / "ft" / "model", d / "pred",
                progress=False, graphs=graphs)
        scored: dict = {}
        score_predictions(held_samples, d / "pred", params["evaluate"], embedder=embedder,
                          progress=False, scored=scored)
    _, rows = scored[("planner", "held")]
    return {r["sample_id"]: {m: r[m] for m in ("variant", *METRICS)} for r in rows
            if r.get("excluded") is None}


def highest_exec(candidates: list[str], figures: dict) -> tuple[str, str]:
    """The highest out-of-fold Exec (mean over seeds), then LCS; a tie keeps the earlier."""
    def key(c):
        mean = figures[c]["mean"]
        return (mean["exec"], mean["lcs"], -candidates.index(c))

    return ("highest out-of-fold Exec (mean over seeds), then LCS; a tie keeps the earlier of "
            + ", ".join(candidates)), max(candidates, key=key)


def exec_gain_above_zero(candidates: list[str], figures: dict) -> tuple[str, str]:
    """A costlier option over the first only when its Exec gain's interval is above 0."""
    base = candidates[0]
    better = [c for c in candidates[1:] if figures[c][f"vs_{base}"]["exec"]["low"] > 0]
    rule = (f"a candidate other than {base} only when its out-of-fold Exec gain over {base} "
            "has a 95 % interval above 0 (the highest such gain); else " + base)
    return rule, max(better, key=lambda c: figures[c][f"vs_{base}"]["exec"]["diff"],
                     default=base)


@dataclass(frozen=True)
class Choice:
    """A planner option's candidates (name -> Hydra overrides; the first is the baseline) and
    the rule, fixed before any figure, that picks one from their out-of-fold figures."""
    candidates: dict[str, list[str]]
    rule: Callable[[list[str], dict], tuple[str, str]]


CHOICES = {
    "tricl_norm": Choice({"none": ["finetune.tiny.tricl_norm=none"],
                          "standardise": ["finetune.tiny.tricl_norm=standardise"],
                          "layernorm": ["finetune.tiny.tricl_norm=layernorm"]}, highest_exec),
    # joint costs an encoder pass per step, so its rule asks for a gain beyond the noise
    "joint": Choice({"separate": ["finetune.joint.enabled=false"],
                     "joint": ["finetune.joint.enabled=true"]}, exec_gain_above_zero),
}


def choose(name: str, candidates: list[str], figures: dict) -> tuple[str, str]:
    """(the rule, in words; the candidate it picks) from each candidate's out-of-fold figures
    (``mean`` and, past the first, ``vs_<first>`` intervals), by choice ``name``'s rule."""
    return CHOICES[name].rule(candidates, figures)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="an ActPlan-1K workspace's artifact folder")
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "actplan1k"))
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--choice", choices=sorted(CHOICES), default="tricl_norm")
    ap.add_argument("--candidates", nargs="+", default=None,
                    help="a subset of the choice's candidates (default: all, in order)")
    ap.add_argument("--epochs", type=int, default=0,
                    help="planner epochs (0: the benchmark's default); fewer to fit a time budget")
    ap.add_argument("--work", default=None,
                    help="folder keeping each (fold, candidate, seed)'s scores: a rerun resumes")
    ap.add_argument("--folds-run", type=int, default=0,
                    help="score only the first N folds (0: all); the report says how many")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--n-boot", type=int, default=10_000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    choice = CHOICES[args.choice].candidates
    args.candidates = args.candidates or list(choice)
    unknown = sorted(set(args.candidates) - set(choice))
    if unknown:
        ap.error(f"--choice {args.choice} has no candidate {', '.join(unknown)} "
                 f"(it has {', '.join(choice)})")

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.embeddings import shared_embedder
    from gala_core.evaluation.intervals import two_level_bootstrap_diff

    data = Path(args.data)
    records = read_table(data / "sft" / "train.parquet", schema.SFT_RECORDS).to_pylist()
    if not records or not any(r.get("tricl_node") for r in records):
        raise SystemExit(f"{data}/sft/train.parquet has no records with TriCL features")
    samples = {s["sample_id"]: s for s in
               read_table(data / "samples.parquet", schema.SAMPLES).to_pylist()
               if s["split"] == "train"}
    folds = folds_by_activity(records, args.folds)
    embedder = shared_embedder()
    # per candidate and seed: every train instance's out-of-fold scores
    oof: dict[str, dict[int, dict[str, dict]]] = {c: {} for c in args.candidates}
    report: dict = {"folds": args.folds, "seeds": args.seeds, "records": len(records),
                    "epochs": args.epochs or "the benchmark's default",
                    "activities": len({r["activity"] for r in records}),
                    "held_per_fold": [len(f) for f in folds], "decoding": "greedy",
                    "folds_scored": len(folds[:args.folds_run or None]),
                    "split": "train (out of fold, grouped by activity); val not read",
                    "candidates": {}, "seconds": {}}
    work = Path(args.work) if args.work else None
    if work:
        work.mkdir(parents=True, exist_ok=True)
    cwd = os.getcwd()
    os.chdir(REPO)
    t_start = time.perf_counter()
    try:
        # fold-major: whenever the run stops, every candidate has the same folds scored
        for k, held_ids in enumerate(folds[:args.folds_run or None]):
            fit = [r for r in records if r["sample_id"] not in held_ids]
            held = [dict(r, split="held") for r in records if r["sample_id"] in held_ids]
            held_samples = [dict(samples[i], split="held") for i in sorted(held_ids)]
            for cand in args.candidates:
                for seed in args.seeds:
                    cache = work / f"fold{k}_{cand}_s{seed}.json" if work else None
                    if cache and cache.is_file():
                        fold_rows = json.loads(cache.read_text())
                    else:
                        t0 = time.perf_counter()
                        fold_rows = run_fold(args, choice[cand], seed, fit, held,
                                             held_samples, data, embedder)
                        report["seconds"][f"fold{k}_{cand}_s{seed}"] = round(
                            time.perf_counter() - t0, 1)
                        if cache:
                            cache.write_text(json.dumps(fold_rows))
                    oof[cand].setdefault(seed, {}).update(fold_rows)
                    print(f"[fold {k + 1}/{len(folds)} {cand} seed {seed}] "
                          f"{pooled(list(fold_rows.values()))}", flush=True)
    finally:
        os.chdir(cwd)
    report["wall_s"] = round(time.perf_counter() - t_start, 1)
    for cand in args.candidates:
        per_seed = {seed: pooled(list(rows.values())) for seed, rows in oof[cand].items()}
        report["candidates"][cand] = {
            "per_seed": per_seed,
            "mean": {m: (round(float(np.mean([p[m] for p in per_seed.values()])), 4)
                         if all(p[m] is not None for p in per_seed.values()) else None)
                     for m in METRICS}}

    base = args.candidates[0]
    for cand in args.candidates[1:]:
        diffs = {}
        for m in METRICS:
            ids = sorted(set.intersection(*(set(oof[c][s]) for c in (base, cand)
                                            for s in args.seeds)))
            ids = [i for i in ids if all(oof[c][s][i].get(m) is not None
                                         for c in (base, cand) for s in args.seeds)]
            scale = 1.0 if m == "lcs" else 100.0
            a = np.array([[oof[cand][s][i][m] * scale for s in args.seeds] for i in ids])
            b = np.array([[oof[base][s][i][m] * scale for s in args.seeds] for i in ids])
            out = two_level_bootstrap_diff(a, b, n_boot=args.n_boot, seed=0)
            diffs[m] = {k: round(v, 4) if isinstance(v, float) else v
                        for k, v in out.items() if k != "per_seed"}
        report["candidates"][cand][f"vs_{base}"] = diffs
    report["interval"] = ("95 % two-level paired bootstrap over seeds and out-of-fold train "
                          "instances (gala_core.evaluation.intervals.two_level_bootstrap_diff)")

    report["choice"] = args.choice
    report["overrides"] = {c: choice[c] for c in args.candidates}
    report["rule"], report["best_of_scored"] = choose(args.choice, args.candidates,
                                                      report["candidates"])
    # a partial run (fewer folds than --folds) is not an out-of-fold estimate over train:
    # it reports its figures and chooses nothing
    report["complete"] = report["folds_scored"] == args.folds
    report["chosen"] = report["best_of_scored"] if report["complete"] else None
    print(f"best of the scored folds: {report['best_of_scored']}; chosen: {report['chosen']}",
          flush=True)
    if args.json:
        from gala_core.provenance import write_results

        write_results(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
