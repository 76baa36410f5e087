"""Fitting the Corr judge on the train split's human labels (stage ``fit-judge``).

In the manner of ActPlan-1K's ``bleu-cls`` classifier, but on the project's own signals
(:data:`gala_core.evaluation.judge.FEATURES`) and small enough to commit: an L2 logistic
regression on standardised features, its coefficients written to a JSON file.

Training pairs: the shipped GPT-4V and Gemini plans of the **train split** with their human
labels, plus the two gold styles scored against each other (style 2 against style-1 references
and the reverse) as extra positive pairs, weighted by ``gold_weight``, and synthetic negatives
made from the train gold plans (:mod:`gala_core.evaluation.negatives`: cut short, no placing,
broken order, swapped objects, another activity's plan), weighted by ``negative_weight``.

Everything is chosen by cross-validation inside the train split, grouped by activity (the
acceptance check runs on activities never seen): the regularisation ``C``, the gold pairs'
and the negatives' weights, the feature set and the decision threshold. The objective is the out-of-fold MCC on the
labelled pairs, subject to the out-of-fold gold acceptance (gold pairs with Exec >= 0.95
judged correct) reaching ``min_gold_acceptance`` and each model's judged-correct rate staying
within ``max_rate_gap`` of its human rate (and, when asked, the unfinished negatives' rejection
reaching ``min_unfinished_rejection``); when no candidate meets the constraints, the one
closest to meeting them wins. Nothing of the val split, and no label outside train, is read.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from gala_core.evaluation.judge import (
    FAILURE_FEATURES,
    FAITHFUL_FEATURES,
    FEATURES,
    REFERENCE_FEATURES,
    UNFINISHED_FEATURES,
    Judge,
    matches_reference,
    never_places,
)

#: Features that read the plan's wording (its text or step order against the reference):
#: the "semantic" set leaves them out, so that a correct plan in another style is not
#: penalised for its style.
WORDING_FEATURES = ("lcs", "lcs_recall", "lcs_precision", "glcs", "glcs_recall",
                    "glcs_precision", "log_length_ratio")
FEATURE_SETS = {"all": FEATURES,
                "semantic": tuple(f for f in FEATURES if f not in WORDING_FEATURES),
                "unfinished": FEATURES + UNFINISHED_FEATURES,
                "unfinished_semantic": tuple(f for f in FEATURES if f not in WORDING_FEATURES)
                + UNFINISHED_FEATURES,
                "faithful": FEATURES + UNFINISHED_FEATURES + FAITHFUL_FEATURES,
                "faithful_semantic": tuple(f for f in FEATURES if f not in WORDING_FEATURES)
                + UNFINISHED_FEATURES + FAITHFUL_FEATURES,
                # + the final state and steps against the reference (issue 30)
                "reference": FEATURES + UNFINISHED_FEATURES + REFERENCE_FEATURES,
                "reference_semantic": tuple(f for f in FEATURES if f not in WORDING_FEATURES)
                + UNFINISHED_FEATURES + REFERENCE_FEATURES,
                # + what kind of check the failing steps fail, against the references'
                "failures": FEATURES + UNFINISHED_FEATURES + REFERENCE_FEATURES
                + FAILURE_FEATURES,
                "failures_semantic": tuple(f for f in FEATURES if f not in WORDING_FEATURES)
                + UNFINISHED_FEATURES + REFERENCE_FEATURES + FAILURE_FEATURES}
#: Negative kinds whose rejection is reported (and constrained) where the whole gold plan is
#: judged correct: issue 15's "unfinished plan" targets.
UNFINISHED_KINDS = ("cut_short", "no_placing")


def _mcc(pred: np.ndarray, gold: np.ndarray) -> float:
    from sklearn.metrics import matthews_corrcoef

    return float(matthews_corrcoef(gold.astype(bool), pred.astype(bool)))


def _auroc(score: np.ndarray, gold: np.ndarray) -> float | None:
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(gold, score)) if 0 < gold.sum() < len(gold) else None


def unfinished_rejection(pred_neg: np.ndarray, neg_rows: Sequence[dict],
                         accepted_gold: set[tuple[str, str]]) -> dict[str, float | None]:
    """Per :data:`UNFINISHED_KINDS`: the share of negatives judged incorrect among those whose
    whole gold pair (``(source, sample_id)`` in ``accepted_gold``) is judged correct."""
    out: dict[str, float | None] = {}
    for kind in UNFINISHED_KINDS:
        idx = [i for i, r in enumerate(neg_rows) if r["kind"] == kind
               and (r.get("source"), r.get("sample_id")) in accepted_gold]
        out[kind] = float(np.mean(~pred_neg[idx])) if idx else None
    return out


class _UnfinishedIndex:
    """:func:`unfinished_rejection` for many thresholds: which negatives are of each kind and
    which gold pairs share each one's ``(source, sample_id)``, worked out once."""

    def __init__(self, neg_rows: Sequence[dict], gold_keys: Sequence[tuple]):
        members: dict[tuple, list[int]] = {}
        for j, key in enumerate(gold_keys):
            members.setdefault(key, []).append(j)
        self.kinds = []
        for kind in UNFINISHED_KINDS:
            rows = [(i, members.get((r.get("source"), r.get("sample_id"))))
                    for i, r in enumerate(neg_rows) if r["kind"] == kind]
            rows = [(i, gold) for i, gold in rows if gold]
            # each negative's gold pairs, flattened: group k is flat[starts[k]:starts[k + 1]]
            flat = np.array([j for _, gold in rows for j in gold], dtype=np.int64)
            starts = np.cumsum([0] + [len(gold) for _, gold in rows[:-1]]).astype(np.int64)
            self.kinds.append((kind, np.array([i for i, _ in rows], dtype=np.int64), flat,
                               starts))

    def __call__(self, pred_neg: np.ndarray, pred_gold: np.ndarray) -> dict[str, float | None]:
        out: dict[str, float | None] = {}
        for kind, neg_idx, flat, starts in self.kinds:
            if not len(neg_idx):
                out[kind] = None
                continue
            accepted = np.logical_or.reduceat(pred_gold[flat], starts)
            idx = neg_idx[accepted]
            out[kind] = float(np.mean(~pred_neg[idx])) if len(idx) else None
        return out


def _fit_lr(X: np.ndarray, y: np.ndarray, w: np.ndarray, C: float):
    from sklearn.linear_model import LogisticRegression

    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale < 1e-9] = 1.0
    model = LogisticRegression(C=C, max_iter=5000, solver="lbfgs")
    model.fit((X - mean) / scale, y, sample_weight=w)
    return mean, scale, model.coef_[0], float(model.intercept_[0])


def _training_set(X: np.ndarray, y: np.ndarray, G: np.ndarray, gold_weight: float,
                  N: np.ndarray, negative_weight: float):
    """(X, y, sample weights): the labelled rows, plus the gold pairs as positives and the
    negatives as negatives at their weights (a weight of 0 leaves them out)."""
    parts = [(X, y, np.ones(len(y)))]
    if gold_weight > 0 and len(G):
        parts.append((G, np.ones(len(G), bool), np.full(len(G), gold_weight)))
    if negative_weight > 0 and len(N):
        parts.append((N, np.zeros(len(N), bool), np.full(len(N), negative_weight)))
    return (np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]))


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
              max_rate_gap: float = 0.08, negatives: Sequence[dict] = (),
              negative_weights: Sequence[float] = (0.0,),
              min_unfinished_rejection: float = 0.0,
              columns: Mapping[str, Sequence[str]] | None = None) -> tuple[Judge, dict[str, Any]]:
    """Fit the judge; returns it and the cross-validation report.

    ``feature_sets`` names the column sets searched, each looked up in ``columns`` (default
    :data:`FEATURE_SETS`; a measurement script passes its own, e.g. with an extra column);

    ``labelled``: rows with the :data:`FEATURES`, ``label`` (bool), ``activity`` and
    ``source`` (the plan source: each source's judged rate is checked against its human rate);
    ``gold_pairs``: rows with the features, ``activity`` and ``exec`` (label True), and
    ``source`` / ``sample_id`` when ``negatives`` are given;
    ``negatives``: synthetic negatives (:mod:`gala_core.evaluation.negatives`) scored like the
    gold pairs, rows with the features, ``activity``, ``kind``, ``source`` (the gold pair they
    were made from) and ``sample_id`` (label False), weighted by each of ``negative_weights``
    in turn (0: left out of the fit, still measured);
    ``min_unfinished_rejection``: out-of-fold constraint on the share of cut-short and
    no-placing negatives judged incorrect where their whole gold pair is judged correct.
    """
    if not labelled:
        raise ValueError("no labelled train pairs to fit the judge on")
    sets = FEATURE_SETS if columns is None else columns
    y = np.array([bool(r["label"]) for r in labelled])
    groups = [r["activity"] for r in labelled]
    sources = np.array([r["source"] for r in labelled])
    g_groups = [r["activity"] for r in gold_pairs]
    g_exec = np.array([float(r["exec"]) >= 0.95 for r in gold_pairs], dtype=bool)
    negatives = list(negatives)
    n_groups = [r["activity"] for r in negatives]
    folds = _folds(groups, n_folds)
    # the reference-relative rule is part of the verdict: its acceptances count in the search
    rule = np.array([matches_reference(r) for r in labelled], dtype=bool)
    g_rule = np.array([matches_reference(r) for r in gold_pairs], dtype=bool)
    vetoed = np.array([never_places(r) for r in labelled], dtype=bool)
    g_vetoed = np.array([never_places(r) for r in gold_pairs], dtype=bool)
    n_rule = np.array([matches_reference(r) for r in negatives], dtype=bool)
    n_vetoed = np.array([never_places(r) for r in negatives], dtype=bool)
    g_keys = [(r.get("source"), r.get("sample_id")) for r in gold_pairs]
    unfinished = _UnfinishedIndex(negatives, g_keys)
    mcc_of: dict[bytes, float] = {}
    weights = [(gw, nw) for gw in gold_weights for nw in (negative_weights if negatives else [0.0])]
    thresholds = np.round(np.arange(0.05, 0.951, 0.01), 2)
    candidates = []
    for set_name in feature_sets:
        names = sets[set_name]
        X = np.array([[float(r[f]) for f in names] for r in labelled])
        G = np.array([[float(r[f]) for f in names] for r in gold_pairs]).reshape(-1, len(names))
        N = np.array([[float(r[f]) for f in names] for r in negatives]).reshape(-1, len(names))
        for C in C_grid:
            for gw, nw in weights:
                oof = np.zeros(len(y))
                g_oof = np.zeros(len(gold_pairs))
                n_oof = np.zeros(len(negatives))
                for held in folds:
                    tr = np.array([g not in held for g in groups])
                    gtr = np.array([g not in held for g in g_groups], dtype=bool)
                    ntr = np.array([g not in held for g in n_groups], dtype=bool)
                    params = _fit_lr(*_training_set(X[tr], y[tr], G[gtr], gw, N[ntr], nw), C)
                    oof[~tr] = _prob(X[~tr], params)
                    if len(gold_pairs):
                        g_oof[~gtr] = _prob(G[~gtr], params)
                    if len(negatives):
                        n_oof[~ntr] = _prob(N[~ntr], params)
                for t in thresholds:
                    pred = ((oof >= t) | rule) & ~vetoed
                    g_pred = ((g_oof >= t) | g_rule) & ~g_vetoed
                    gold_ok = float(np.mean(g_pred[g_exec])) if g_exec.any() else 1.0
                    gap = max(abs(pred[sources == s].mean() - y[sources == s].mean())
                              for s in sorted(set(sources)))
                    shortfall = max(0.0, min_gold_acceptance - gold_ok) + max(
                        0.0, gap - max_rate_gap)
                    rejection: dict[str, float | None] = {}
                    if negatives:
                        n_pred = ((n_oof >= t) | n_rule) & ~n_vetoed
                        rejection = unfinished(n_pred, g_pred)
                        shortfall += sum(max(0.0, min_unfinished_rejection - (v or 0.0))
                                         for v in rejection.values())
                    key = pred.tobytes()  # neighbouring thresholds often give one prediction
                    if key not in mcc_of:
                        mcc_of[key] = _mcc(pred, y)
                    candidates.append((round(shortfall, 9), -round(mcc_of[key], 9), set_name,
                                       C, gw, float(t), gold_ok, gap, nw, rejection,
                                       oof if t == thresholds[0] else None))
    candidates.sort(key=lambda c: (c[0], c[1], c[2], c[3], c[4], c[8], c[5]))
    shortfall, neg_mcc, set_name, C, gw, t, gold_ok, gap, nw, rejection, _ = candidates[0]
    names = sets[set_name]
    X = np.array([[float(r[f]) for f in names] for r in labelled])
    G = np.array([[float(r[f]) for f in names] for r in gold_pairs]).reshape(-1, len(names))
    N = np.array([[float(r[f]) for f in names] for r in negatives]).reshape(-1, len(names))
    mean, scale, coef, intercept = _fit_lr(*_training_set(X, y, G, gw, N, nw), C)
    oof_score = next(c[10] for c in candidates if c[2:5] == (set_name, C, gw) and c[8] == nw
                     and c[10] is not None)

    def r6(v) -> tuple[float, ...]:
        return tuple(round(float(x), 6) for x in v)

    auroc = _auroc(oof_score, y)
    cv = {"feature_set": set_name, "C": C, "gold_weight": gw, "threshold": round(t, 6),
          "oof_mcc": round(-neg_mcc, 6),
          "oof_auroc": round(auroc, 6) if auroc is not None else None, "oof_gold_acceptance": round(gold_ok, 6),
          "oof_max_rate_gap": round(float(gap), 6), "constraints_met": bool(shortfall == 0.0),
          "n_labelled": len(labelled), "n_gold_pairs": len(gold_pairs), "folds": n_folds,
          "candidates": len(candidates)}
    if negatives:
        cv.update({"negative_weight": nw, "n_negatives": len(negatives),
                   "oof_unfinished_rejection": {k: (round(v, 6) if v is not None else None)
                                                for k, v in rejection.items()}})
    judge = Judge(tuple(names), r6(mean), r6(scale), r6(coef), round(intercept, 6),
                  round(t, 6), {"fit": cv})
    return judge, cv


def _matrix(rows: list[dict], names) -> np.ndarray:
    return np.array([[float(r[f]) for f in names] for r in rows]).reshape(-1, len(names))


def oof_probabilities(rows: dict, cv: dict, fit_kinds: Sequence[str], n_folds: int,
                      columns: Mapping[str, Sequence[str]] | None = None) -> dict:
    """One grid point's out-of-fold P(correct) of every row: per activity fold (dealt as
    :func:`fit_judge` deals them), one fit on the other folds' labelled rows, gold pairs at
    ``gold_weight`` and negatives of ``fit_kinds`` at ``negative_weight``.

    Args:
        rows (dict): ``labelled``, ``gold`` and ``negatives`` row lists (the features,
            ``activity``, ``label`` on the labelled rows, ``kind`` on the negatives).
        cv (dict): the grid point: ``feature_set``, ``C``, ``gold_weight`` and optionally
            ``negative_weight`` (0).
        fit_kinds (Sequence[str]): the negative kinds the fit reads (the others are scored).
        n_folds (int): activity folds.
        columns (Mapping, optional): feature set name -> its columns (default
            :data:`FEATURE_SETS`).

    Returns:
        dict: ``lab``, ``gold``, ``neg``: each row list's probabilities.
    """
    names = (FEATURE_SETS if columns is None else columns)[cv["feature_set"]]
    lab, gold = rows["labelled"], rows["gold"]
    negs = rows["negatives"]
    fit_neg = [r["kind"] in fit_kinds for r in negs]
    X, G, N = _matrix(lab, names), _matrix(gold, names), _matrix(negs, names)
    y = np.array([bool(r["label"]) for r in lab])
    folds = _folds([r["activity"] for r in lab], n_folds)
    probs = {k: np.zeros(len(v)) for k, v in (("lab", lab), ("gold", gold), ("neg", negs))}
    nw = cv.get("negative_weight", 0.0)
    for held in folds:
        tr = np.array([r["activity"] not in held for r in lab], dtype=bool)
        gtr = np.array([r["activity"] not in held for r in gold], dtype=bool)
        ntr = np.array([r["activity"] not in held for r in negs], dtype=bool)
        params = _fit_lr(*_training_set(X[tr], y[tr], G[gtr], cv["gold_weight"],
                                              N[ntr & np.array(fit_neg, dtype=bool)], nw),
                            cv["C"])
        for key, M, keep in (("lab", X, tr), ("gold", G, gtr), ("neg", N, ntr)):
            if len(M):
                probs[key][~keep] = _prob(M[~keep], params)
    return probs


def oof_verdicts(rows: dict, cv: dict, fit_kinds: Sequence[str], n_folds: int,
                 columns: Mapping[str, Sequence[str]] | None = None) -> dict:
    """One grid point's out-of-fold verdicts on every row, folds grouped by activity (the
    measurement scripts' view of :func:`fit_judge`'s search): :func:`oof_probabilities` at
    ``cv["threshold"]``, OR-ed with the reference rule and vetoed as the judge is.

    Returns:
        dict: boolean verdicts ``lab``, ``gold``, ``neg`` and the labelled rows' ``lab_prob``.
    """
    lab, gold, negs = rows["labelled"], rows["gold"], rows["negatives"]
    probs = oof_probabilities(rows, cv, fit_kinds, n_folds, columns)
    t = cv["threshold"]

    def verdict(key, rws):
        rule = np.array([matches_reference(r) for r in rws], dtype=bool)
        veto = np.array([never_places(r) for r in rws], dtype=bool)
        return ((probs[key] >= t) | rule) & ~veto

    return {"lab": verdict("lab", lab), "gold": verdict("gold", gold),
            "neg": verdict("neg", negs), "lab_prob": probs["lab"]}
