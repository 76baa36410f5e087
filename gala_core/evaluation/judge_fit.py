"""Fitting the Corr judge on the train split's human labels (stage ``fit-judge``).

In the manner of ActPlan-1K's ``bleu-cls`` classifier, but on the project's own signals
(:data:`gala_core.evaluation.judge.FEATURES`) and small enough to commit: an L2 logistic
regression on standardised features, its coefficients written to a JSON file.

Training pairs: the shipped GPT-4V and Gemini plans of the **train split** with their human
labels, plus the two gold styles scored against each other (style 2 against style-1 references
and the reverse) as extra positive pairs, weighted by ``gold_weight``.

Everything is chosen by cross-validation inside the train split, grouped by activity (the
acceptance check runs on activities never seen): the regularisation ``C``, the gold pairs'
weight, the feature set and the decision threshold. The objective is the out-of-fold MCC on the
labelled pairs, subject to the out-of-fold gold acceptance (gold pairs with Exec >= 0.95
judged correct) reaching ``min_gold_acceptance`` and each model's judged-correct rate staying
within ``max_rate_gap`` of its human rate; when no candidate meets the constraints, the one
closest to meeting them wins. Nothing of the val split, and no label outside train, is read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gala_core.evaluation.judge import FEATURES, Judge, matches_reference, never_places

#: Features that read the plan's wording (its text or step order against the reference):
#: the "semantic" set leaves them out, so that a correct plan in another style is not
#: penalised for its style.
WORDING_FEATURES = ("lcs", "lcs_recall", "lcs_precision", "glcs", "glcs_recall",
                    "glcs_precision", "log_length_ratio")
FEATURE_SETS = {"all": FEATURES,
                "semantic": tuple(f for f in FEATURES if f not in WORDING_FEATURES)}


def _mcc(pred: np.ndarray, gold: np.ndarray) -> float:
    tp = float(np.sum(pred & gold))
    tn = float(np.sum(~pred & ~gold))
    fp = float(np.sum(pred & ~gold))
    fn = float(np.sum(~pred & gold))
    denom = math.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    return (tp * tn - fp * fn) / denom if denom else 0.0


def _fit_lr(X: np.ndarray, y: np.ndarray, w: np.ndarray, C: float):
    from sklearn.linear_model import LogisticRegression

    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale < 1e-9] = 1.0
    model = LogisticRegression(C=C, max_iter=5000, solver="lbfgs")
    model.fit((X - mean) / scale, y, sample_weight=w)
    return mean, scale, model.coef_[0], float(model.intercept_[0])


def _prob(X: np.ndarray, params) -> np.ndarray:
    mean, scale, coef, intercept = params
    z = np.clip(intercept + ((X - mean) / scale) @ coef, -60, 60)
    return 1.0 / (1.0 + np.exp(-z))


def _folds(groups: Sequence[str], n_folds: int) -> list[set[str]]:
    """Activities dealt round-robin into folds in sorted order (deterministic, balanced)."""
    acts = sorted(set(groups))
    return [set(acts[k::n_folds]) for k in range(n_folds)]


def fit_judge(labelled: list[dict], gold_pairs: list[dict], *,
              C_grid: Sequence[float] = (0.03, 0.1, 0.3, 1.0),
              gold_weights: Sequence[float] = (0.0, 0.25, 0.5, 1.0),
              feature_sets: Sequence[str] = ("all", "semantic"),
              n_folds: int = 5, min_gold_acceptance: float = 0.85,
              max_rate_gap: float = 0.08) -> tuple[Judge, dict[str, Any]]:
    """Fit the judge; returns it and the cross-validation report.

    ``labelled``: rows with the :data:`FEATURES`, ``label`` (bool), ``activity`` and
    ``source`` (the plan source: each source's judged rate is checked against its human rate);
    ``gold_pairs``: rows with the features, ``activity`` and ``exec`` (label True).
    """
    if not labelled:
        raise ValueError("no labelled train pairs to fit the judge on")
    y = np.array([bool(r["label"]) for r in labelled])
    groups = [r["activity"] for r in labelled]
    sources = np.array([r["source"] for r in labelled])
    g_groups = [r["activity"] for r in gold_pairs]
    g_exec = np.array([float(r["exec"]) >= 0.95 for r in gold_pairs], dtype=bool)
    folds = _folds(groups, n_folds)
    # the reference-relative rule is part of the verdict: its acceptances count in the search
    rule = np.array([matches_reference(r) for r in labelled], dtype=bool)
    g_rule = np.array([matches_reference(r) for r in gold_pairs], dtype=bool)
    vetoed = np.array([never_places(r) for r in labelled], dtype=bool)
    g_vetoed = np.array([never_places(r) for r in gold_pairs], dtype=bool)
    thresholds = np.round(np.arange(0.05, 0.951, 0.01), 2)
    candidates = []
    for set_name in feature_sets:
        names = FEATURE_SETS[set_name]
        X = np.array([[float(r[f]) for f in names] for r in labelled])
        G = np.array([[float(r[f]) for f in names] for r in gold_pairs]).reshape(-1, len(names))
        for C in C_grid:
            for gw in gold_weights:
                oof = np.zeros(len(y))
                g_oof = np.zeros(len(gold_pairs))
                for held in folds:
                    tr = np.array([g not in held for g in groups])
                    gtr = np.array([g not in held for g in g_groups], dtype=bool)
                    Xa = np.vstack([X[tr], G[gtr]]) if gw > 0 else X[tr]
                    ya = np.concatenate([y[tr], np.ones(int(gtr.sum()), bool)]) if gw > 0 else y[tr]
                    wa = np.concatenate([np.ones(int(tr.sum())), np.full(int(gtr.sum()), gw)]) \
                        if gw > 0 else np.ones(int(tr.sum()))
                    params = _fit_lr(Xa, ya, wa, C)
                    oof[~tr] = _prob(X[~tr], params)
                    if len(gold_pairs):
                        g_oof[~gtr] = _prob(G[~gtr], params)
                for t in thresholds:
                    pred = ((oof >= t) | rule) & ~vetoed
                    g_pred = ((g_oof >= t) | g_rule) & ~g_vetoed
                    gold_ok = float(np.mean(g_pred[g_exec])) if g_exec.any() else 1.0
                    gap = max(abs(pred[sources == s].mean() - y[sources == s].mean())
                              for s in sorted(set(sources)))
                    shortfall = max(0.0, min_gold_acceptance - gold_ok) + max(
                        0.0, gap - max_rate_gap)
                    candidates.append((round(shortfall, 9), -round(_mcc(pred, y), 9), set_name,
                                       C, gw, float(t), gold_ok, gap))
    candidates.sort(key=lambda c: (c[0], c[1], c[2], c[3], c[4], c[5]))
    shortfall, neg_mcc, set_name, C, gw, t, gold_ok, gap = candidates[0]
    names = FEATURE_SETS[set_name]
    X = np.array([[float(r[f]) for f in names] for r in labelled])
    G = np.array([[float(r[f]) for f in names] for r in gold_pairs]).reshape(-1, len(names))
    Xa = np.vstack([X, G]) if gw > 0 else X
    ya = np.concatenate([y, np.ones(len(G), bool)]) if gw > 0 else y
    wa = np.concatenate([np.ones(len(y)), np.full(len(G), gw)]) if gw > 0 else np.ones(len(y))
    mean, scale, coef, intercept = _fit_lr(Xa, ya, wa, C)

    def r6(v) -> tuple[float, ...]:
        return tuple(round(float(x), 6) for x in v)

    cv = {"feature_set": set_name, "C": C, "gold_weight": gw, "threshold": round(t, 6),
          "oof_mcc": round(-neg_mcc, 6), "oof_gold_acceptance": round(gold_ok, 6),
          "oof_max_rate_gap": round(float(gap), 6), "constraints_met": shortfall == 0.0,
          "n_labelled": len(labelled), "n_gold_pairs": len(gold_pairs), "folds": n_folds,
          "candidates": len(candidates)}
    judge = Judge(tuple(names), r6(mean), r6(scale), r6(coef), round(intercept, 6),
                  round(t, 6), {"fit": cv})
    return judge, cv
