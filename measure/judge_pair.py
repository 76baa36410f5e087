"""The MiniLM pair classifier for Corr on ActPlan-1K train, out of fold (issue 30).

Reads the **train split only** (val is never loaded here) and the scored train rows that
``measure/judge_select.py --cache DIR`` writes (labelled plans, cross-style gold pairs,
synthetic negatives; ``--rows``). Then:

1. pair inputs (:func:`gala_core.evaluation.pair.pair_inputs`): each labelled GPT-4V / Gemini
   plan against the reference its judge row reads (``SHIPPED_SOURCES``: GPT-4V against gold
   style 1, Gemini against style 2) with its human label; gold style 2 against style 1 as a
   positive; a seeded subsample of the negatives of the fit's kinds
   (``evaluate.judge_fit.negatives.kinds``) as negatives;
2. one pair model per activity fold (``judge_fit._folds`` over the labelled rows' activities,
   ``evaluate.judge_fit.folds``) trained on the other folds' pairs, predicting the held-out
   fold's labelled, gold (both directions) and fit-kind negative rows: out-of-fold
   P(correct) for every row the judge's fit reads;
3. reports the pair classifier alone (MCC at a fixed 0.5, AUROC, judged vs human rates, gold
   acceptance, negatives rejected) and as a judge feature: ``pair_prob`` added to the
   reference feature sets and run through ``judge_fit.fit_judge`` with ``evaluate.judge_fit``'s
   search, next to today's judge on the same rows (``results/judge_select.json``).

Seeded, one process on ``--threads`` torch threads (1). ``--probe-steps N`` times N training
steps and exits.

    nice -n 10 python measure/judge_pair.py --rows /tmp/jsel/judge_select_strict.json \\
        --json results/judge_pair.json
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import resource
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.evaluation import judge_fit as jf  # noqa: E402
from gala_core.evaluation import pair  # noqa: E402
from gala_core.evaluation.negatives import KINDS  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import write_results  # noqa: E402

#: today's judge search (evaluate.judge_fit.feature_sets) with the pair probability added
PAIR_SETS = {"reference_pair": "reference", "reference_semantic_pair": "reference_semantic"}


def cpu_s() -> float:
    """CPU seconds of this process (user + system)."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def alone(inputs: dict, probs: dict, t: float = 0.5) -> dict:
    """The pair classifier's own verdicts at ``t``: agreement with people, rates, gold
    acceptance and negatives rejected."""
    from sklearn.metrics import matthews_corrcoef, roc_auc_score

    lab = inputs["labelled"]
    y = np.array([r["label"] for r in lab])
    p = probs["labelled"]
    src = np.array([r["source"] for r in lab])
    rates = {s: {"human": round(float(y[src == s].mean()), 4),
                 "judged": round(float((p[src == s] >= t).mean()), 4)} for s in sorted(set(src))}
    gsrc = np.array([r["source"] for r in inputs["gold"]])
    ksrc = np.array([r["kind"] for r in inputs["negatives"]])
    return {"threshold": t, "oof_mcc": round(float(matthews_corrcoef(y, p >= t)), 4),
            "oof_auroc": round(float(roc_auc_score(y, p)), 4), "rates": rates,
            "max_rate_gap": round(max(abs(b["human"] - b["judged"]) for b in rates.values()), 4),
            "gold_judged_correct": {s: round(float((probs["gold"][gsrc == s] >= t).mean()), 4)
                                    for s in sorted(set(gsrc))},
            "negatives_rejected": {k: round(float((probs["negatives"][ksrc == k] < t).mean()), 4)
                                   for k in sorted(set(ksrc))}}


def as_feature(rows: dict, fit_cfg: dict, fit_kinds: list[str]) -> dict:
    """``fit_judge`` over the reference sets + ``pair_prob`` (``evaluate.judge_fit``'s grid)."""
    neg_cfg = fit_cfg["negatives"]
    # measured here only: the committed judge and its FEATURE_SETS are unchanged
    columns = {name: (*jf.FEATURE_SETS[base], "pair_prob") for name, base in PAIR_SETS.items()}
    c0 = cpu_s()
    _, cv = jf.fit_judge(
        rows["labelled"], rows["gold"], C_grid=fit_cfg["C_grid"],
        gold_weights=fit_cfg["gold_weights"], feature_sets=list(PAIR_SETS),
        n_folds=fit_cfg["folds"], min_gold_acceptance=fit_cfg["min_gold_acceptance"],
        max_rate_gap=fit_cfg["max_rate_gap"],
        negatives=[r for r in rows["negatives"] if r["kind"] in fit_kinds],
        negative_weights=neg_cfg["weights"],
        min_unfinished_rejection=neg_cfg["min_unfinished_rejection"], columns=columns)
    return {**cv, "fit_cpu_seconds": round(cpu_s() - c0, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--rows", required=True,
                    help="scored train rows (measure/judge_select.py --cache DIR writes "
                         "DIR/judge_select_strict.json)")
    ap.add_argument("--today", default=str(REPO / "results" / "judge_select.json"))
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--freeze", type=int, default=5, help="frozen encoder layers (of 6)")
    ap.add_argument("--max-tokens", type=int, default=256)
    ap.add_argument("--lr", type=float, default=5e-5)
    ap.add_argument("--head-lr", type=float, default=1e-3)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--negatives", type=int, default=232,
                    help="negatives (of the fit's kinds) in the pair model's training rows")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--probe-steps", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads of the pair models' training and prediction")
    ap.add_argument("--activities", type=int, default=0,
                    help="smoke run: only the first N train activities (sorted)")
    ap.add_argument("--probs", default=None,
                    help="JSON of the out-of-fold probabilities: read when it exists (the pair "
                         "models are not retrained), written otherwise")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    c_start, t_start = cpu_s(), time.perf_counter()
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    fit_cfg = cfg["judge_fit"]
    fit_kinds = list(fit_cfg["negatives"]["kinds"])
    rows_path = Path(a.rows)
    if not rows_path.is_file():
        raise SystemExit(f"{rows_path}: no scored rows; run measure/judge_select.py --cache DIR")
    rows = json.loads(rows_path.read_text())
    if a.activities:
        keep = set(sorted({r["activity"] for r in rows["labelled"]})[: a.activities])
        rows = {k: [r for r in rows[k] if r["activity"] in keep]
                for k in ("labelled", "gold", "negatives")}
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    train = [s for s in samples if s["split"] == "train"]  # val is never read here
    del samples
    # the judge_select rows were scored with every kind, from evaluate.judge_fit.negatives.seed
    plans = pair.negative_plans(train, seed=int(fit_cfg["negatives"]["seed"]), kinds=list(KINDS))
    rows = {**rows, "negatives": [r for r in rows["negatives"] if r["kind"] in fit_kinds]}
    inputs = pair.pair_inputs(train, rows, plans)
    for key in inputs:
        for r, src in zip(inputs[key], rows[key]):
            r["source"] = src["source"]
            r["kind"] = src.get("kind")
    neg_pick = pair.subsample(len(inputs["negatives"]), a.negatives, a.seed)
    predict_rows = inputs["labelled"] + inputs["gold"] + inputs["negatives"]
    picked = set(neg_pick)
    is_train = ([True] * len(inputs["labelled"])
                + [r["source"] == "gold_2_vs_1" for r in inputs["gold"]]
                + [i in picked for i in range(len(inputs["negatives"]))])
    train_rows = [r for r, t in zip(predict_rows, is_train) if t]
    folds = jf._folds([r["activity"] for r in rows["labelled"]], int(fit_cfg["folds"]))
    load = functools.partial(pair.load_pair_model, max_tokens=a.max_tokens,
                             freeze_layers=a.freeze, seed=a.seed)
    train_kw = {"epochs": a.epochs, "lr": a.lr, "head_lr": a.head_lr,
                "batch_size": a.batch_size, "seed": a.seed, "num_threads": a.threads}
    setup_cpu = cpu_s() - c_start
    print(f"setup {setup_cpu:.0f} CPU s; {len(train_rows)} training pairs, "
          f"{len(predict_rows)} predicted", flush=True)
    if a.probe_steps:
        probe = [train_rows[i] for i in pair.subsample(len(train_rows),
                                                       a.probe_steps * a.batch_size, a.seed)]
        model = load()
        log = pair.train_pair_model(model, probe, **{**train_kw, "epochs": 1})
        c0 = cpu_s()
        pair.predict_pair(model, probe)
        print(json.dumps({**log, "predict_cpu_s_per_row": (cpu_s() - c0) / len(probe),
                          "frozen_cpu_s_per_row": log["frozen_cpu_s"] / len(probe)}))
        return 0

    def progress(k: int, log: dict) -> None:
        print(f"fold {k}: {json.dumps(log)} (CPU so far {cpu_s() - c_start:.0f} s)", flush=True)

    cached = bool(a.probs and Path(a.probs).is_file())
    if cached:
        saved = json.loads(Path(a.probs).read_text())
        probs, logs, pair_cpu = np.array(saved["probs"]), saved["logs"], saved["cpu_s"]
        if len(probs) != len(predict_rows):
            raise SystemExit(f"{a.probs}: {len(probs)} probabilities for {len(predict_rows)} rows")
    else:
        c0 = cpu_s()
        probs, logs = pair.oof_pair_probs(load, predict_rows,
                                          [r["activity"] for r in predict_rows], is_train, folds,
                                          on_fold=progress, **train_kw)
        pair_cpu = cpu_s() - c0
        if a.probs:
            Path(a.probs).write_text(json.dumps({"probs": probs.tolist(), "logs": logs,
                                                 "cpu_s": pair_cpu}))
    if np.isnan(probs).any():
        raise SystemExit(f"{int(np.isnan(probs).sum())} rows in no activity fold")
    n_lab, n_gold = len(inputs["labelled"]), len(inputs["gold"])
    by_key = {"labelled": probs[:n_lab], "gold": probs[n_lab:n_lab + n_gold],
              "negatives": probs[n_lab + n_gold:]}
    for key, p in by_key.items():
        for r, v in zip(rows[key], p):
            r["pair_prob"] = float(v)
    report = {"pair_rows": {
        "training": {"labelled": n_lab, "gold_2_vs_1": sum(r["source"] == "gold_2_vs_1"
                                                           for r in inputs["gold"]),
                     "negatives": len(neg_pick), "negatives_of": len(inputs["negatives"]),
                     "negative_kinds": fit_kinds},
        "predicted": {"labelled": n_lab, "gold": n_gold, "negatives": len(inputs["negatives"])},
        "reference": "labelled: GPT-4V against gold style 1, Gemini against gold style 2 "
                     "(the rows the judge reads); gold: each style against the other"},
        "model": {"encoder": "all-MiniLM-L6-v2", "freeze_layers": a.freeze,
                  "max_tokens": a.max_tokens, **train_kw, "folds": len(folds),
                  "folds_by": "activity (judge_fit._folds over the labelled rows)"},
        "alone": alone(inputs, by_key),
        "fold_logs": [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in lg.items()
                       if k != "epoch_loss"} | {"epoch_loss": [round(x, 4) for x in
                                                               lg["epoch_loss"]]}
                      for lg in logs],
        "cpu_seconds": {"setup": round(setup_cpu, 1), "pair_oof": round(pair_cpu, 1)}}
    print("alone", json.dumps(report["alone"]), flush=True)
    report["as_judge_feature"] = as_feature(rows, fit_cfg, fit_kinds)
    today = json.loads(Path(a.today).read_text())["readings"]["strict"]
    today_path = Path(a.today).resolve()
    source = (today_path.relative_to(REPO).as_posix() if today_path.is_relative_to(REPO)
              else str(today_path))
    report["today"] = {"source": f"{source} (strict, candidate reference)",
                       "n_labelled": today["n_labelled"], "n_gold_pairs": today["n_gold_pairs"],
                       **{k: today["candidates"]["reference"][k]
                          for k in ("chosen", "oof_mcc", "oof_auroc", "max_rate_gap")}}
    report["notes"] = [
        "pair_prob of a row is out of fold, but the judge's own CV trains on rows whose "
        "pair_prob came from models that saw its held-out fold (stacking with shared folds): "
        "the combination's figure is slightly optimistic",
        "the grid point inside fit_judge is chosen on the same out-of-fold MCC (as for today's "
        "judge)", "val is never read"]
    # probabilities read from --probs: their CPU is the run that wrote them, counted on top
    report["cpu_seconds"]["total"] = round(cpu_s() - c_start + (pair_cpu if cached else 0.0), 1)
    report["cpu_seconds"]["pair_oof_read_from_cache"] = cached
    report["wall_seconds"] = round(time.perf_counter() - t_start, 1)
    print("as feature", json.dumps({k: report["as_judge_feature"][k] for k in (
        "feature_set", "oof_mcc", "oof_auroc", "oof_gold_acceptance", "oof_max_rate_gap",
        "constraints_met")}), flush=True)
    if a.json:
        write_results(a.json, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
