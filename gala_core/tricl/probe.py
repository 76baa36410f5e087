"""Linear probe: how much of an object's room its embedding carries.

The target is the node's reference room (:func:`gala_core.scene.rooms.object_rooms`: its BDDL
``inroom``, else the room of what it rests on / in, followed up the support chain); it is
ground truth for this check only, never an input of the encoder.

The probe is a multinomial logistic regression on standardised features, fit on the train
split's nodes and scored (accuracy) on every split present; the same protocol runs once on
the TriCL node embeddings w_i and once on the raw text embeddings E_θ(c_i). Its L2 strength C
is picked from the ``C`` grid by grouped k-fold cross-validation *inside* the train split,
folds by activity (val and test activities are unseen, so a fold holds out whole activities);
val never chooses anything. Objects without a reference room are left out; a split without
labelled nodes scores null.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gala_core.errors import ConfigError


def _fit(features: np.ndarray, labels: np.ndarray, C: float, max_iter: int):
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    model = make_pipeline(StandardScaler(), LogisticRegression(C=C, max_iter=max_iter, tol=1e-3))
    return model.fit(features, labels)


def choose_C(features: np.ndarray, labels: np.ndarray, groups: np.ndarray,
             grid: Sequence[float], folds: int, max_iter: int) -> tuple[float, float | None]:
    """(C, its mean held-out accuracy): the C of ``grid`` with the best mean accuracy over
    activity-grouped folds (first on ties). With too few activities to fold, the first C
    and no accuracy."""
    from sklearn.model_selection import GroupKFold

    grid = [float(c) for c in grid]
    n_groups = len(set(groups))
    if n_groups < 2:
        return grid[0], None
    splitter = GroupKFold(n_splits=min(folds, n_groups))
    scores = []
    for C in grid:
        accs = []
        for fit_rows, held_rows in splitter.split(features, labels, groups):
            if len(set(labels[fit_rows])) < 2:
                continue
            model = _fit(features[fit_rows], labels[fit_rows], C, max_iter)
            accs.append(float(np.mean(model.predict(features[held_rows]) == labels[held_rows])))
        scores.append(float(np.mean(accs)) if accs else -1.0)
    best = int(np.argmax(scores))
    return grid[best], (scores[best] if scores[best] >= 0 else None)


def probe_accuracy(features: np.ndarray, rooms: Sequence[str | None], splits: Sequence[str],
                   groups: Sequence[str], C: Sequence[float] = (0.01, 0.1, 1.0), folds: int = 3,
                   max_iter: int = 300, fit_split: str = "train") -> dict[str, dict]:
    """{split: {"accuracy": acc | None, "n": labelled nodes, "C": chosen C}} for every split
    (``fit_split`` included: its training accuracy), and ``<fit_split>_cv``: the grouped
    cross-validated accuracy inside ``fit_split`` at the chosen C (val-free comparison)."""
    grid = [C] if isinstance(C, (int, float)) else list(C)
    if not grid or not all(isinstance(c, (int, float)) and c > 0 for c in grid):
        raise ConfigError(f"tricl.probe.C must be a positive number or a list of them, got {C!r}",
                          path="params.yaml")
    rooms_arr = np.array([r or "" for r in rooms], dtype=object).astype(str)
    splits_arr = np.asarray(splits, dtype=object)
    groups_arr = np.asarray(groups, dtype=object)
    labelled = rooms_arr != ""
    fit = labelled & (splits_arr == fit_split)
    classes = sorted(set(rooms_arr[fit]))
    model, chosen, cv_acc = None, None, None
    if len(classes) >= 2:
        chosen, cv_acc = choose_C(features[fit], rooms_arr[fit], groups_arr[fit], grid, folds, max_iter)
        model = _fit(features[fit], rooms_arr[fit], chosen, max_iter)
    out: dict[str, dict] = {}
    for split in sorted(set(splits_arr)):
        rows = labelled & (splits_arr == split)
        n = int(rows.sum())
        if n == 0 or not classes:
            acc = None
        elif model is None:  # one room in train: the probe can only predict it
            acc = float(np.mean(rooms_arr[rows] == classes[0]))
        else:
            acc = float(np.mean(model.predict(features[rows]) == rooms_arr[rows]))
        out[split] = {"accuracy": None if acc is None else round(acc, 4), "n": n, "C": chosen}
    out[f"{fit_split}_cv"] = {"accuracy": None if cv_acc is None else round(cv_acc, 4),
                              "n": int(fit.sum()), "C": chosen}
    return out
