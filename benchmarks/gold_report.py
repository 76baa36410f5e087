"""Gold-plan and human-agreement report for the symbolic simulator.

Usage::

    .venv/bin/python benchmarks/gold_report.py [--root DATA] [--hand-capacity N|none]
        [--proximity spot|room|any] [--threshold 0.6] [--no-embedder] [--failures]

Prints, for the jsonl ``gold_gpt`` and ``gold_gemini`` plans of every instance (skipping the
instances whose BDDL is malformed and those without a gold plan): Exec (mean share of
executable steps, and share of fully executable plans) and Corr (share of plans whose final
state satisfies the goal); then every gold plan still failing with its cause, categorised
as an annotation error (a step that names no scene object, an unknown verb, a plan that
does not do what the goal asks) or a simulator gap (a step judged infeasible by a rule);
then the agreement (MCC, confusion matrix) of Corr with the human labels of the GPT-4V and
Gemini plans (``pos_*`` / ``neg_*``), pooled, per model and per split.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.bddl import load_problem  # noqa: E402
from gala_core.errors import BddlError  # noqa: E402
from gala_core.grounding import Grounder  # noqa: E402
from gala_core.plans import parse_plan  # noqa: E402
from gala_core.simulator import SimConfig, simulate  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def load_instances(root: Path):
    """Yield dicts: activity, variant, split, path, problem (or error), row."""
    splits = {}
    for line in (root / "bleu-cls/data/activities.txt").read_text().splitlines():
        if line.strip():
            act, split = line.split("\t")
            splits[act.strip()] = split.strip()
    cache: dict[Path, object] = {}
    for line in (root / "bleu-cls/data/finetuning_data.jsonl").read_text().splitlines():
        if not line.strip():
            continue
        row = json.loads(line)
        parts = row["path"].split("/")
        activity, variant = parts[-3], parts[-2]
        bddl = root / "bddl/activity_definitions" / activity / f"problem{variant}.bddl"
        if bddl not in cache:
            try:
                cache[bddl] = load_problem(bddl)
            except (BddlError, OSError) as exc:
                cache[bddl] = exc
        yield {"activity": activity, "variant": variant, "split": splits.get(activity, "?"),
               "path": row["path"], "problem": cache[bddl], "row": row}


def mcc(tp: int, fp: int, fn: int, tn: int) -> float:
    den = math.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    return (tp * tn - fp * fn) / den if den else 0.0


SIM_GAP_MARKERS = ("not within reach", "hands full", "is closed", "inside closed",
                   "cannot be opened", "cannot be switched", "fixture", "no cleaning tool",
                   "no knife", "not holding", "relative to itself", "internal error")


def failure_cause(result) -> str:
    if result.first_failure is None:
        return "annotation error (goal not reached: " + "; ".join(result.unsatisfied[:3]) + ")"
    idx, reason = result.first_failure
    step = result.trace[idx]["raw"]
    if reason.startswith(("unknown object", "unknown target", "unknown verb", "not an action",
                          "no object")):
        return f"annotation error (step {idx} '{step}': {reason})"
    return f"simulator gap (step {idx} '{step}': {reason})"


def run(root: Path, cfg: SimConfig, embedder, show_failures: bool) -> dict:
    out: dict = {}
    gold = {k: [] for k in ("gold_gpt", "gold_gemini")}
    failures = []
    conf = defaultdict(Counter)  # key -> Counter(tp, fp, fn, tn)
    skipped = Counter()
    for inst in load_instances(root):
        prob = inst["problem"]
        if isinstance(prob, Exception):
            skipped["malformed bddl"] += 1
            continue
        grounder = Grounder(prob, embedder=embedder, threshold=cfg.grounding_threshold)
        for key in gold:
            plans = inst["row"].get(key) or []
            if not plans:
                skipped[f"no {key}"] += 1
                continue
            res = simulate(prob, parse_plan(plans[0]), grounder=grounder, config=cfg)
            gold[key].append(res)
            if not (res.goal_satisfied and res.fully_executable):
                failures.append((key, inst["path"], failure_cause(res)))
        for model in ("gpt", "gemini"):
            for label, field in ((1, f"pos_{model}"), (0, f"neg_{model}")):
                for plan in inst["row"].get(field) or []:
                    res = simulate(prob, parse_plan(plan), grounder=grounder, config=cfg)
                    pred = int(res.goal_satisfied)
                    cell = {(1, 1): "tp", (0, 1): "fp", (1, 0): "fn", (0, 0): "tn"}[(label, pred)]
                    for k in ("pooled", f"model={model}", f"split={inst['split']}",
                              f"{model}/{inst['split']}"):
                        conf[k][cell] += 1
    for key, results in gold.items():
        n = len(results)
        out[key] = {
            "n": n,
            "exec_step_mean": sum(r.exec_score for r in results) / n if n else 0.0,
            "exec_plan_share": sum(r.fully_executable for r in results) / n if n else 0.0,
            "corr": sum(r.goal_satisfied for r in results) / n if n else 0.0,
        }
    out["skipped"] = dict(skipped)
    out["agreement"] = {
        k: {**dict(c), "mcc": round(mcc(c["tp"], c["fp"], c["fn"], c["tn"]), 4)}
        for k, c in sorted(conf.items())
    }
    out["failures"] = failures
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--hand-capacity", default="none")
    ap.add_argument("--proximity", default=SimConfig.proximity)
    ap.add_argument("--threshold", type=float, default=SimConfig.grounding_threshold)
    ap.add_argument("--clean-needs-tool", action="store_true")
    ap.add_argument("--slice-needs-tool", action="store_true")
    ap.add_argument("--no-require-open", action="store_true")
    ap.add_argument("--no-embedder", action="store_true")
    ap.add_argument("--failures", action="store_true", help="list every failing gold plan")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cap = None if a.hand_capacity.lower() in ("none", "inf", "0") else int(a.hand_capacity)
    cfg = SimConfig(hand_capacity=cap, proximity=a.proximity, grounding_threshold=a.threshold,
                    clean_needs_tool=a.clean_needs_tool, require_open=not a.no_require_open, slice_needs_tool=a.slice_needs_tool)
    embedder = None
    if not a.no_embedder:
        from gala_core.embeddings import shared_embedder
        embedder = shared_embedder()
    out = run(Path(a.root), cfg, embedder, a.failures)
    if a.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"config: {cfg}")
    print(f"skipped: {out['skipped']}")
    for key in ("gold_gpt", "gold_gemini"):
        g = out[key]
        print(f"{key:12s} n={g['n']:3d}  Exec(step mean)={g['exec_step_mean']:.3f}  "
              f"Exec(plan fully executable)={g['exec_plan_share']:.3f}  Corr={g['corr']:.3f}")
    print("\nagreement of Corr with human labels (tp fp fn tn, MCC):")
    for k, c in out["agreement"].items():
        print(f"  {k:18s} tp={c.get('tp', 0):3d} fp={c.get('fp', 0):3d} fn={c.get('fn', 0):3d} "
              f"tn={c.get('tn', 0):3d}  MCC={c['mcc']:.3f}")
    cats = Counter(f[2].split(" (")[0] for f in out["failures"])
    print(f"\nfailing gold plans: {len(out['failures'])} {dict(cats)}")
    if a.failures:
        for key, path, cause in out["failures"]:
            print(f"  [{key}] {path}: {cause}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
