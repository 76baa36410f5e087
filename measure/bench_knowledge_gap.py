"""Does the hypergraph knowledge G_k help the tiny planner? 3 seeds, paired bootstrap.

For ``sft.knowledge`` = ``refined`` (TriCL's G_k) and ``none`` (task text only, the paper's
"w/o Hyper"), builds the SFT records from the pipeline's artifacts, trains the tiny planner
with each seed of ``--seeds`` (params.yaml's ``finetune`` otherwise), decodes the val split
greedily and checks every plan against the instance's BDDL goal (Goal; on generated
households Corr is the same check). The difference refined - none on the counterfactual
instances gets a 95 % interval by a paired bootstrap over instances
(:func:`gala_core.evaluation.intervals.paired_bootstrap_diff`; each instance's value is its
mean over the seeds). Written to ``--out`` with the git revision and a hash of the params
read, so a results file names what produced it.

    dvc repro tricl-encode && python measure/bench_knowledge_gap.py

Needs data/{samples,objects}.parquet and data/tricl/knowledge.parquet. Also records wall and
CPU seconds (the machine may be shared: CPU seconds are what an idle core would take).
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]

from gala_core.provenance import stamp, write_results  # noqa: E402

KNOWLEDGE = ("refined", "none")
PARAM_KEYS = ("sft", "finetune", "planner", "evaluate", "demo_data", "tricl")


def params_hash(params: dict) -> str:
    used = {k: params.get(k) for k in PARAM_KEYS}
    return hashlib.sha256(json.dumps(used, sort_keys=True).encode()).hexdigest()[:16]


def goal_by_sample(samples: list[dict], pred_path: Path, params: dict) -> dict[str, float]:
    """Goal (0/1) of the greedy tiny plan of every instance in ``pred_path``."""
    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.evaluation.metrics import score_samples

    preds = read_table(pred_path, schema.PREDICTIONS).to_pylist()
    plans = {p["sample_id"]: list(p["plan"]) for p in preds
             if p["planner"] == "tiny" and p["decoding"] == "greedy"}
    chosen = [s for s in samples if s["sample_id"] in plans]
    cfg = dict(params["evaluate"], judge="goal")
    rows = score_samples(chosen, plans, {}, cfg, progress=False)
    return {r["sample_id"]: float(r["goal"] or 0.0) for r in rows}


def main(argv: list[str] | None = None) -> int:
    import yaml

    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.evaluation.intervals import paired_bootstrap_diff
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.predict import predict
    from gala_core.pipeline.sft_build import sft_build

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(REPO_ROOT / "data"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--split", default="val")
    ap.add_argument("--n-boot", type=int, default=10_000)
    ap.add_argument("--out", default=str(REPO_ROOT / "results" / "demo_knowledge_gap.json"))
    ap.add_argument("--knowledge", nargs="+", default=list(KNOWLEDGE), choices=KNOWLEDGE)
    ap.add_argument("--keep", default=None, help="keep records, models and predictions "
                    "here; a knowledge setting whose predictions are all there is reused")
    args = ap.parse_args(argv)
    data = Path(args.data)
    params = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    samples = [s for s in read_table(data / "samples.parquet", schema.SAMPLES).to_pylist()
               if s["split"] == args.split]
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    goals: dict[str, dict[int, dict[str, float]]] = {k: {} for k in KNOWLEDGE}
    with tempfile.TemporaryDirectory(prefix="gala-gap-") as tmp:
        tmp = Path(args.keep or tmp)
        for knowledge in args.knowledge:
            p = copy.deepcopy(params)
            p["sft"]["knowledge"] = knowledge
            sft_dir = tmp / f"sft_{knowledge}"
            done = {sd: tmp / f"pred_{knowledge}_{sd}" / f"{args.split}.parquet"
                    for sd in args.seeds}
            if args.keep and all(path.is_file() for path in done.values()):
                for seed, path in done.items():  # --keep: a finished run is reused
                    goals[knowledge][seed] = goal_by_sample(samples, path, p)
                continue
            sft_build(p, data / "samples.parquet", data / "objects.parquet",
                      data / "tricl" / "knowledge.parquet", sft_dir, progress=False)
            for other in sft_dir.glob("*.parquet"):  # predict decodes every split but train
                if other.stem not in ("train", args.split):
                    other.unlink()
            for seed in args.seeds:
                ps = copy.deepcopy(p)
                ps["finetune"]["seed"] = seed
                ps["finetune"]["resume"] = "never"
                ps["planner"]["num_candidates"] = 1  # greedy only: the comparison's row
                out = tmp / f"ft_{knowledge}_{seed}"
                finetune(ps, sft_dir, out, progress=False)
                predict(ps, sft_dir, data / "objects.parquet", out / "model",
                        tmp / f"pred_{knowledge}_{seed}", progress=False)
                goals[knowledge][seed] = goal_by_sample(
                    samples, tmp / f"pred_{knowledge}_{seed}" / f"{args.split}.parquet", ps)
                print(f"{knowledge} seed {seed}: goal "
                      f"{sum(goals[knowledge][seed].values()) / len(goals[knowledge][seed]):.3f}",
                      flush=True)
    import numpy as np

    result: dict = {**stamp(), "params_hash": params_hash(params),
                    "split": args.split, "seeds": args.seeds, "metric": "goal (greedy)",
                    "n_boot": args.n_boot, "per_variant": {}}
    if set(args.knowledge) != set(KNOWLEDGE):
        print(json.dumps({k: {sd: sum(g.values()) / len(g) for sd, g in v.items()}
                          for k, v in goals.items()}))
        return 0
    for variant in ("counterfactual", "normal", "all"):
        ids = sorted(s["sample_id"] for s in samples
                     if variant == "all" or s["variant"] == variant)
        a = np.array([[goals["refined"][sd][i] for sd in args.seeds] for i in ids])
        b = np.array([[goals["none"][sd][i] for sd in args.seeds] for i in ids])
        result["per_variant"][variant] = {
            "n": len(ids),
            "refined_goal_per_seed": [round(float(x), 4) for x in a.mean(axis=0)],
            "none_goal_per_seed": [round(float(x), 4) for x in b.mean(axis=0)],
            "refined_goal": round(float(a.mean()), 4), "none_goal": round(float(b.mean()), 4),
            "difference": {k: (round(v, 4) if isinstance(v, float) else v) for k, v in
                           paired_bootstrap_diff(a, b, n_boot=args.n_boot, seed=0).items()},
        }
    result["wall_seconds"] = round(time.perf_counter() - t_wall, 1)
    result["cpu_seconds"] = round(time.process_time() - t_cpu, 1)
    out = Path(args.out)
    write_results(out, result)
    cf = result["per_variant"]["counterfactual"]
    d = cf["difference"]
    print(f"counterfactual {args.split} (n = {cf['n']}): G_k {100 * cf['refined_goal']:.1f} vs "
          f"none {100 * cf['none_goal']:.1f}; difference {100 * d['diff']:.1f} "
          f"[{100 * d['low']:.1f}, {100 * d['high']:.1f}] (95 % paired bootstrap) -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
