"""Where the chosen Corr judge disagrees with people on train, out of fold (the judge card).

Reads ``results/judge_select.json`` (the chosen reading and candidate, and that candidate's
grid point) and the scored train rows ``measure/judge_select.py --cache`` left, recomputes the
candidate's out-of-fold verdicts (folds grouped by activity, the same fits) and counts the
false positives and false negatives on train's labelled plans by generic evidence: the
strict goal reached or not, the reference's final state recalled in full or not, steps not
written as actions, a switch-on or a placement no reference makes, an instance count the
task names and the plan falls short of, the counterfactual variant, and the kind of check
(reach, closed container, hand, affordance) its failing steps fail beyond what the references
fail. Train only.

    python measure/judge_failures.py --select results/judge_select.json --cache /tmp/jsel \
        --json results/judge_failures.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gala_core.evaluation.judge import FAILURE_KINDS
from gala_core.evaluation.judge_fit import oof_verdicts
from gala_core.provenance import write_results

REPO = Path(__file__).resolve().parents[1]

#: Generic evidence a disagreement is counted under (a plan can fall under several).
EVIDENCE = {
    "goal_reached": lambda r: r["goal"] == 1.0,
    "goal_missed": lambda r: r["goal"] == 0.0,
    "reference_state_recalled": lambda r: r["ref_state_recall"] >= 1.0 - 1e-9,
    "reference_state_half_or_less": lambda r: r["ref_state_recall"] <= 0.5,
    "steps_not_actions": lambda r: r["format_steps"] > 0,
    "extra_switch_on": lambda r: r["extra_switch_on"] > 0,
    "extra_placement": lambda r: r["extra_placements"] > 0,
    "text_count_short": lambda r: r["text_count_shortfall"] > 0,
    "exec_below_0.95": lambda r: r["exec"] < 0.95,
    "counterfactual": lambda r: r["counterfactual"] == 1.0,
    # the kind of check its failing steps fail, beyond what the references fail
    # (gala_core.evaluation.judge.FAILURE_FEATURES)
    **{f"{kind}_failures_beyond_reference":
       (lambda r, k=f"{kind}_failures_excess": r[k] > 0) for kind in FAILURE_KINDS},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--select", default=str(REPO / "results" / "judge_select.json"))
    ap.add_argument("--cache", required=True)
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    import yaml

    fit_cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]["judge_fit"]
    sel = json.loads(Path(a.select).read_text())
    reading, cand = sel["chosen"]["reading"], sel["chosen"]["candidate"]
    chosen = sel["readings"][reading]["candidates"][cand]["chosen"]
    rows = json.loads((Path(a.cache) / f"judge_select_{reading}.json").read_text())
    v = oof_verdicts(rows, chosen, fit_cfg["negatives"]["kinds"], fit_cfg["folds"])
    lab = rows["labelled"]
    y = np.array([bool(r["label"]) for r in lab])
    out: dict = {"reading": reading, "candidate": cand, "n": len(lab),
                 "source": "select file " + sel.get("git_revision", "?")}
    for name, mask in (("false_positive", v["lab"] & ~y), ("false_negative", ~v["lab"] & y),
                       ("true_positive", v["lab"] & y), ("true_negative", ~v["lab"] & ~y)):
        idx = np.flatnonzero(mask)
        out[name] = {"n": int(len(idx)),
                     "by_source": {s: int(sum(lab[i]["source"] == s for i in idx))
                                   for s in sorted({r["source"] for r in lab})},
                     "evidence": {k: int(sum(f(lab[i]) for i in idx))
                                  for k, f in EVIDENCE.items()},
                     "activities": int(len({lab[i]["activity"] for i in idx}))}
    print(json.dumps(out, indent=1))
    if a.json:
        write_results(a.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
