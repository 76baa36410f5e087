"""The committed Corr judge against issue 15's part-2 targets: train out-of-fold, val beside.

Reads the fit-judge stage's report (activity-grouped out-of-fold figures on train, written by
``stages/fit_judge.py --report``) and measures the committed judge on val with the evaluate
stage's own code: agreement with the human labels (MCC, AUROC, judged vs human rate per
model) and, from ``measure/judge_negatives.py``'s JSON, the unfinished gold plans. Val is
measured here, never tuned on.

    python measure/judge_fit_report.py --fit-report data/actplan1k/metrics/fit_judge.json \
        --negatives results/judge_negatives.json --json results/judge_fit.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.evaluation import metrics as ev  # noqa: E402
from gala_core.evaluation import reports  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import stamp, write_results  # noqa: E402

TARGETS = {"oof_mcc": ">= 0.65", "max_rate_gap": "<= 0.05", "gold_acceptance": ">= 0.85",
           "cut_short_rejection": ">= 0.90", "no_placing_rejection": ">= 0.90"}


def val_agreement(samples: list[dict], cfg: dict) -> dict:
    """MCC / AUROC of the committed judge and each model's judged vs human rate on val."""
    from sklearn.metrics import matthews_corrcoef, roc_auc_score

    val = [s for s in samples if s["split"] == "val"]
    rows, _, _ = ev.run_sources(val, list(reports.LABELS), cfg, progress=False)
    pairs = list(reports.labelled_rows(val, rows))
    y = [label for _, _, label in pairs]
    pred = [r["corr"] == 1.0 for _, r, _ in pairs]
    out = {"n": len(pairs), "mcc": round(float(matthews_corrcoef(y, pred)), 4),
           "auroc": round(float(roc_auc_score(y, [r["judge_score"] for _, r, _ in pairs])), 4)}
    for src in reports.LABELS:
        sub = [(r["corr"], label) for s, r, label in pairs if s == src]
        out[src] = {"judged_rate": round(sum(c for c, _ in sub) / len(sub), 4),
                    "human_rate": round(sum(lab for _, lab in sub) / len(sub), 4)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--fit-report", required=True)
    ap.add_argument("--negatives", default=str(REPO / "results" / "judge_negatives.json"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    fit = json.loads(Path(a.fit_report).read_text())
    negatives = json.loads(Path(a.negatives).read_text())
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    params_hash = hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]
    unf = fit.get("oof_unfinished_rejection") or {}
    report = {
        **stamp(), "evaluate_params_sha256_16": params_hash,
        "targets": TARGETS,
        "train_oof": {"oof_mcc": fit["oof_mcc"], "oof_auroc": fit.get("oof_auroc"),
                      "max_rate_gap": fit["oof_max_rate_gap"],
                      "gold_acceptance": fit["oof_gold_acceptance"],
                      "cut_short_rejection": unf.get("cut_short"),
                      "no_placing_rejection": unf.get("no_placing")},
        "fit": fit,
        "val": {"agreement": val_agreement(samples, cfg),
                "unfinished_gold": negatives["splits"].get("val")},
        "unfinished_gold_whole_judge_train": negatives["splits"].get("train"),
    }
    print(json.dumps(report["train_oof"]), json.dumps(report["val"]))
    if a.json:
        write_results(a.json, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
