"""Hostile plans cost `gala evaluate` no more than an ordinary plan (issue 15, part 3).

Scores one ActPlan-1K train instance with the evaluate stage's own code path (a predictions
JSONL read by ``read_predictions``, then ``score_samples``: parsing, simulation, LCS, judge,
with the embedder's text cache emptied before every run)
once with its gold plan and once with each hostile plan, and prints the seconds each costs
over the ordinary one (target: <= 2 s each):

    python measure/bench_hostile_plans.py [--root DATA] [--repeat 3] [--json OUT]

Hostile plans: 100,000 characters in one line (one word; and calls with an unclosed
parenthesis), 10,000 lines, binary bytes, emoji, unbalanced brackets. The embedder is loaded
before timing, so every figure is the plan's own cost.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.data.hostile_plans import hostile_plans  # noqa: E402
from gala_core.evaluation import metrics as ev  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import write_results  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per plan")
    ap.add_argument("--json", default=None, help="write the figures here")
    a = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    sample = next(s for s in samples if s["split"] == "train" and s["bddl_ok"] and s["gold_1"])
    from gala_core.embeddings import shared_embedder
    from gala_core.evaluation.judge import load_judge

    embedder, judge = shared_embedder(), load_judge(cfg.get("judge_model") or None)
    plans = {"ordinary": "\n".join(sample["gold_1"]), **hostile_plans()}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in plans.items():
            path = Path(tmp) / f"{name}.jsonl"
            path.write_text(json.dumps({"sample_id": sample["sample_id"], "plan": text}) + "\n",
                            encoding="utf-8")
            best, row = float("inf"), None
            for _ in range(max(1, a.repeat)):
                # cold: the embedder's text cache would hide the second run's MiniLM passes
                getattr(embedder, "_cache", {}).clear()
                t0 = time.perf_counter()
                parsed, _ = ev.read_predictions(path)
                rows = ev.score_samples([sample], parsed, {sample["sample_id"]: sample["gold_1"]},
                                        cfg, embedder=embedder, progress=False, judge=judge)
                best, row = min(best, time.perf_counter() - t0), rows[0]
            results[name] = {"chars": len(text), "seconds": round(best, 4),
                             "n_steps": row["n_steps"], "exec": row["exec"],
                             "corr": row["corr"], "first_failure": row["first_failure_reason"]}
    base = results["ordinary"]["seconds"]
    for name, r in results.items():
        r["over_ordinary_s"] = round(r["seconds"] - base, 4)
        r["within_2s"] = r["over_ordinary_s"] <= 2.0
        print(f"{name:30s} {r['chars']:>7d} chars  {r['n_steps']:>4d} steps  "
              f"{r['seconds']:.3f} s  (+{r['over_ordinary_s']:.3f} s)  corr={r['corr']}")
    ok = all(r["within_2s"] for r in results.values())
    print("all within 2 s of the ordinary plan" if ok else "SOME HOSTILE PLAN COSTS > 2 s MORE")
    if a.json:
        write_results(a.json, {"sample_id": sample["sample_id"], "results": results})
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
