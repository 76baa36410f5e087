"""What issue 30's second-gold-style target costs in agreement with people (train only).

Reads the scored train rows that ``measure/judge_select.py --cache DIR`` writes (the labelled
GPT-4V / Gemini plans, the cross-style gold pairs, the synthetic negatives; val is never read).
For the committed judge's feature set , ``C`` and negatives' weight (``gala_core/resources/corr_judge.json``,
``meta.fit``) and each gold-pair weight of ``--gold-weights`` (the weight of the gold pairs as
extra positives in the fit, as ``evaluate.judge_fit.gold_weights`` searches it), it computes
out-of-fold probabilities for every row (``judge_fit.oof_probabilities``: 5 activity folds), then,
with the judge's veto (the reference places goal objects, the candidate none) and without it,
over the thresholds 0.01 ... 0.99:

- ``best``: the highest out-of-fold MCC whose rate gap (judged against human correct rate, per
  model) is within ``evaluate.judge_fit.max_rate_gap``: the fit's own rule, at this weight;
- ``at_target``: the highest MCC among the thresholds where the second gold style, scored with
  the first as reference, is judged correct >= 85 % of the time (the target), with its rate
  gap and each of the issue's mutations' rejection; null when no threshold gets there;
- ``frontier``: for each threshold, (style-2 judged correct, MCC, rate gap), drawn in
  ``--png`` (one curve per weight and veto setting).

Figures come from one fit per fold and weight (no grid search inside), so they are the
judge's own out-of-fold figures at the committed setting, not optimistic choices among many.

    python measure/judge_tradeoff.py --rows /tmp/jsel/judge_select_strict.json \\
        --json results/judge_tradeoff.json --png results/judge_tradeoff.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]

from gala_core.evaluation import judge_fit as jf  # noqa: E402
from gala_core.evaluation.judge import matches_reference, never_places  # noqa: E402
from gala_core.provenance import write_results  # noqa: E402

#: The issue's mutations (names of gala_core.evaluation.negatives.KINDS) and targets.
MUTATIONS = ("cut_short", "repeat_first_half", "drop_last_third", "no_placing", "no_opening")
SECOND_STYLE = "gold_2_vs_1"
STYLE_TARGET = 0.85
THRESHOLDS = np.round(np.arange(0.01, 0.995, 0.01), 2)


def sweep(rows: dict, probs: dict, veto: bool) -> list[dict]:
    """Per threshold: MCC, rate gap, style-2 acceptance and each mutation's rejection."""
    from sklearn.metrics import matthews_corrcoef

    lab, gold, negs = rows["labelled"], rows["gold"], rows["negatives"]
    y = np.array([bool(r["label"]) for r in lab])
    src = np.array([r["source"] for r in lab])
    second = np.array([r["source"] == SECOND_STYLE for r in gold], dtype=bool)
    kinds = np.array([r["kind"] for r in negs])
    if not second.any() or not all((kinds == k).any() for k in MUTATIONS):
        raise SystemExit("the rows lack the second gold style or one of the mutations")

    def flags(rws, fn):
        return np.array([fn(r) for r in rws], dtype=bool)

    rule = {k: flags(v, matches_reference) for k, v in (("lab", lab), ("gold", gold),
                                                         ("neg", negs))}
    vetoed = {k: (flags(v, never_places) if veto else np.zeros(len(v), dtype=bool))
              for k, v in (("lab", lab), ("gold", gold), ("neg", negs))}
    out = []
    for t in THRESHOLDS:
        v = {k: ((probs[k] >= t) | rule[k]) & ~vetoed[k] for k in probs}
        gap = max(abs(float(v["lab"][src == s].mean()) - float(y[src == s].mean()))
                  for s in sorted(set(src)))
        out.append({"threshold": float(t), "mcc": round(float(matthews_corrcoef(y, v["lab"])), 4),
                    "max_rate_gap": round(gap, 4),
                    "second_style_judged_correct": round(float(v["gold"][second].mean()), 4),
                    "mutation_rejected": {k: round(float((~v["neg"][kinds == k]).mean()), 4)
                                          for k in MUTATIONS}})
    return out


def summarise(points: list[dict], max_gap: float) -> dict:
    within = [p for p in points if p["max_rate_gap"] <= max_gap]
    at = [p for p in points if p["second_style_judged_correct"] >= STYLE_TARGET]
    key = lambda p: (p["mcc"], -p["threshold"])  # noqa: E731
    return {"best": max(within, key=key) if within else None,
            "at_target": max(at, key=key) if at else None,
            "max_second_style": max(p["second_style_judged_correct"] for p in points)}


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, r in results.items():
        pts = r["frontier"]
        ax.plot([p["second_style_judged_correct"] for p in pts], [p["mcc"] for p in pts],
                label=name, lw=1.2)
    ax.axvline(STYLE_TARGET, color="grey", ls="--", lw=0.8)
    ax.set_xlabel("second gold style judged correct (style 1 as reference)")
    ax.set_ylabel("out-of-fold MCC with people (train)")
    ax.set_title("Corr judge: agreement against the second-style target", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", required=True,
                    help="scored train rows (measure/judge_select.py --cache DIR writes "
                         "DIR/judge_select_strict.json)")
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--judge", default=str(REPO / "gala_core" / "resources" / "corr_judge.json"))
    ap.add_argument("--gold-weights", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0, 4.0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--png", default=None)
    a = ap.parse_args(argv)
    rows_path = Path(a.rows)
    if not rows_path.is_file():
        raise SystemExit(f"{rows_path}: no scored rows; run measure/judge_select.py --cache DIR")
    rows = json.loads(rows_path.read_text())
    fit_cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]["judge_fit"]
    fit = json.loads(Path(a.judge).read_text())["meta"]["fit"]
    results = {}
    for gw in a.gold_weights:
        cv = {"feature_set": fit["feature_set"], "C": fit["C"], "gold_weight": gw,
              "negative_weight": fit.get("negative_weight", 0.0)}
        probs = jf.oof_probabilities(rows, cv, list(fit_cfg["negatives"]["kinds"]),
                                     fit_cfg["folds"])
        for veto in (True, False):
            points = sweep(rows, probs, veto)
            name = f"gold weight {gw:g}, {'veto' if veto else 'no veto'}"
            results[name] = {"gold_weight": gw, "veto": veto,
                             **summarise(points, fit_cfg["max_rate_gap"]), "frontier": points}
            s = results[name]
            print(name, json.dumps({"best": s["best"] and {k: s["best"][k] for k in (
                "threshold", "mcc", "max_rate_gap", "second_style_judged_correct")},
                "at_target": s["at_target"] and {k: s["at_target"][k] for k in (
                    "threshold", "mcc", "max_rate_gap")},
                "max_second_style": s["max_second_style"]}))
    if a.png:
        plot(results, Path(a.png))
    if a.json:
        write_results(Path(a.json), {
            "judge": {k: fit.get(k) for k in ("feature_set", "C", "threshold", "gold_weight",
                                              "negative_weight")},
            "rows": {k: len(rows[k]) for k in ("labelled", "gold", "negatives")},
            "max_rate_gap": fit_cfg["max_rate_gap"], "second_style_target": STYLE_TARGET,
            "mutations": list(MUTATIONS), "folds": fit_cfg["folds"], "results": results,
            "notes": ["train only: val is never read",
                      "one fit per fold and weight: the committed judge's C and features"]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
