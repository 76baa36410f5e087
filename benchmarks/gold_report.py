"""Gold-plan and human-agreement report for the symbolic simulator, for parameter sweeps.

Scores the shipped gold plans (both styles) and the human-labelled GPT-4V / Gemini plans with
the evaluate stage's own code, under ``params.yaml``'s ``evaluate`` section with overrides:

    python benchmarks/gold_report.py [--root DATA] [--set proximity=room] [--set hand_capacity=2]
        [--failures] [--json]

Prints gold Exec (mean step share, share of fully executable plans), Goal (strict) and Corr
(the judge) per style, the agreement of Corr, Goal and the "LCS >= t" judge with the human
labels (t fit on train), and the failing gold plans grouped by cause (``--failures`` lists each one).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.evaluation import metrics as ev  # noqa: E402
from gala_core.evaluation import reports as rep  # noqa: E402


def _value(text: str):
    return yaml.safe_load(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override evaluate.simulator.KEY (or evaluate.KEY for "
                         "grounding_threshold / lcs_threshold)")
    ap.add_argument("--failures", action="store_true", help="list every failing gold plan")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    cfg["simulator"] = dict(cfg.get("simulator") or {})
    for item in a.set:
        key, _, value = item.partition("=")
        target = cfg if key in ("grounding_threshold", "lcs_threshold") else cfg["simulator"]
        target[key] = _value(value)
    samples, _ = load_dataset("actplan1k", a.root, progress=False)
    rows, metrics, _ = ev.run_sources(samples, ["gold", "gold_2", "gpt4v", "gemini"], cfg,
                                      progress=False)
    report = rep.agreement(samples, rows, fit_split=cfg.get("agreement_fit_split", "train"))
    failures_md, causes = rep.gold_failure_report(samples, rows)
    gold = {}
    for src in ("gold", "gold_2"):
        scored = [r for r in rows[src] if r["excluded"] is None]
        gold[src] = {"n": len(scored), "exec": metrics[src]["all"]["exec"],
                     "fully_executable": sum(r["exec"] == 1.0 for r in scored) / len(scored),
                     "corr": metrics[src]["all"]["corr"], "goal": metrics[src]["all"]["goal"]}
    if a.json:
        print(json.dumps({"config": cfg, "gold": gold, "agreement": report, "causes": causes},
                         indent=1))
        return 0
    print(f"evaluate config: {json.dumps(cfg, sort_keys=True)}")
    for src, g in gold.items():
        print(f"{src:7s} n={g['n']}  Exec={g['exec']:.3f}  fully executable="
              f"{g['fully_executable']:.3f}  Goal={g['goal']:.3f}  Corr (judge)={g['corr']:.3f}")
    print()
    print(rep.agreement_markdown(report))
    for src, c in causes.items():
        print(f"{src}: {c['failing']}/{c['plans']} failing: {c['causes']}")
    if a.failures:
        print()
        print(failures_md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
