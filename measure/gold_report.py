"""Gold-plan and human-agreement report for the symbolic simulator, for parameter sweeps.

Scores the shipped gold plans (both styles) and the human-labelled GPT-4V / Gemini plans with
the evaluate stage's own code, under ``params.yaml``'s ``evaluate`` section with overrides:

    python measure/gold_report.py [--root DATA] [--set proximity=room] [--set hand_capacity=2]
        [--failures] [--json] [--goal-out results/gold_goal.json]

Prints gold Exec (mean step share, share of fully executable plans), Goal (strict) and Corr
(the judge) per style, the agreement of Corr, Goal and the "LCS >= t" judge with the human
labels (t fit on train), and the failing gold plans grouped by cause (``--failures`` lists each one).

``--goal-out FILE`` instead measures the goal check itself: the share of gold plans (both
styles) that reach their BDDL goal per split under each ``evaluate.simulator.reading``
(strict, faithful), and the train failures of the faithful reading grouped by the kind of goal
literal left unsatisfied (``gold_failures``); written with the git revision. Val is measured,
never tuned on.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.evaluation import metrics as ev  # noqa: E402
from gala_core.evaluation import reports as rep  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import stamp  # noqa: E402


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
    ap.add_argument("--goal-out", default=None, metavar="FILE",
                    help="measure gold goal reach per reading and split; write FILE")
    a = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    cfg["simulator"] = dict(cfg.get("simulator") or {})
    for item in a.set:
        key, _, value = item.partition("=")
        target = cfg if key in ("grounding_threshold", "lcs_threshold") else cfg["simulator"]
        target[key] = _value(value)
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    if a.goal_out:
        return goal_report(samples, cfg, Path(a.goal_out))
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


def _literal_kind(conjunct: str) -> str:
    """``(forall (?x - cat) (inside ?x bin.n.01_1))`` -> ``forall inside``: the cause class."""
    words = re.findall(r"\((not |forall|exists|forpairs|fornpairs|forn|or|and|imply)?\s*\(?([a-z_]+)",
                       conjunct)
    head = conjunct[1:].split(" ", 1)[0]
    preds = [p for _, p in words if p not in ("not", "forall", "exists", "forpairs", "fornpairs",
                                               "forn", "or", "and", "imply")]
    negated = conjunct.startswith("(not ")
    pred = preds[0] if preds else head
    return (f"{head} " if head in ("forall", "exists", "forpairs", "fornpairs", "forn", "or",
                                     "imply") else "") + ("not " if negated else "") + pred


def goal_report(samples: list[dict], cfg: dict, out: Path) -> int:
    """Gold goal reach per reading and split, train failures of the faithful one by cause."""
    from collections import Counter

    report: dict = {**stamp(), "readings": {}, "target":
                    "both gold styles reach their goal in >= 85 % of train instances"}
    for reading in ("strict", "faithful"):
        run_cfg = {**cfg, "judge": "goal",
                   "simulator": {**cfg["simulator"], "reading": reading}}
        rows, _, _ = ev.run_sources(samples, ["gold", "gold_2"], run_cfg, progress=False)
        block: dict = {}
        for src, src_rows in rows.items():
            for split in sorted({r["split"] for r in src_rows}):
                scored = [r for r in src_rows if r["split"] == split and r["excluded"] is None]
                block.setdefault(src, {})[split] = {
                    "n": len(scored),
                    "goal_reached": round(sum(r["goal"] for r in scored) / len(scored), 4)}
        causes: Counter = Counter()
        failing: Counter = Counter()
        for src, src_rows in rows.items():
            for r in src_rows:
                if r["split"] == "train" and r["excluded"] is None and not r["goal"]:
                    failing[src] += 1
                    for conj in r["unsatisfied"]:
                        causes[_literal_kind(conj)] += 1
        report["readings"][reading] = {
            "goal": block,
            "gold_failures": {"train_failing_plans": dict(failing),
                              "unsatisfied_literals_by_kind": dict(causes.most_common())}}
        print(reading, json.dumps(block))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
