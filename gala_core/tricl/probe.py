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
from typing import Any

import numpy as np

from gala_core.errors import ConfigError


def _fit(features: np.ndarray, labels: np.ndarray, C: float, max_iter: int):
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    model = make_pipeline(StandardScaler(), LogisticRegression(C=C, max_iter=max_iter, tol=1e-3))
    return model.fit(features, labels)


# rows per feature matrix the probe scores at once (float64: 16,384 x 384 is 48 MB)
SCORE_ROWS = 16384


class Features:
    """Feature rows of the probe, read in order: an in-memory matrix, or the rows a callable
    yields chunk by chunk (a Parquet column read in batches), so the probe holds only the rows
    it fits on plus one chunk. ``rows(index)`` yields float64 matrices of the sorted row
    indices ``index``, at most :data:`SCORE_ROWS` at a time."""

    def __init__(self, matrix: np.ndarray | None = None, scan=None):
        self.matrix, self.scan = matrix, scan  # scan(): iterator of (first row, float32 block)

    def rows(self, index: np.ndarray):
        if self.matrix is not None:
            for k in range(0, len(index), SCORE_ROWS):
                yield np.asarray(self.matrix[index[k:k + SCORE_ROWS]], dtype=np.float64)
            return
        buf: list[np.ndarray] = []
        have = 0
        for first, block in self.scan():
            lo, hi = np.searchsorted(index, [first, first + len(block)])
            if hi > lo:
                buf.append(np.asarray(block[index[lo:hi] - first], dtype=np.float64))
                have += int(hi - lo)
            while have >= SCORE_ROWS:
                rows = np.concatenate(buf)
                yield rows[:SCORE_ROWS]
                buf, have = ([rows[SCORE_ROWS:]] if len(rows) > SCORE_ROWS else []), \
                    len(rows) - SCORE_ROWS
        if have:
            yield np.concatenate(buf)

    def take(self, index: np.ndarray) -> np.ndarray:
        parts = list(self.rows(index))
        return np.concatenate(parts) if parts else np.zeros((0, 0))


def _score(features: Features, index: np.ndarray, jobs: list[tuple[Any, np.ndarray]],
           labels: np.ndarray) -> list[float]:
    """Accuracy of each ``(model, mask over index)`` job on its rows, from one read of the
    rows ``index``: each chunk is scored by every job on the rows of its mask."""
    hits, k = [0] * len(jobs), 0
    for block in features.rows(index):
        rows = slice(k, k + len(block))
        for j, (model, mask) in enumerate(jobs):
            part = mask[rows]
            if part.any():
                chosen = block if part.all() else block[part]
                hits[j] += int(np.sum(model.predict(chosen) == labels[index[rows]][part]))
        k += len(block)
    return [h / max(1, int(mask.sum())) for h, (_, mask) in zip(hits, jobs)]


def fit_subset(fit: np.ndarray, cap: int, seed: int) -> np.ndarray:
    """The rows the probe fits on (sorted): all of ``fit`` (row indices), or a seeded uniform
    sample of ``cap`` of them when there are more (``tricl.probe.max_fit_nodes``; 0: no cap)."""
    if not cap or len(fit) <= cap:
        return fit
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(fit, size=cap, replace=False))


def choose_C(features: Features, labels: np.ndarray, groups: np.ndarray, fit: np.ndarray,
             sampled: np.ndarray, X: np.ndarray, grid: Sequence[float], folds: int,
             max_iter: int) -> tuple[float, float | None]:
    """(C, its mean held-out accuracy): the C of ``grid`` with the best mean accuracy over
    activity-grouped folds of the rows ``fit`` (first on ties); each fold's probes fit on its
    part of ``sampled`` (``fit`` itself without a cap; ``X`` their features) and score every
    held-out row. With too few activities to fold, the first C and no accuracy."""
    from sklearn.model_selection import GroupKFold

    grid = [float(c) for c in grid]
    n_groups = len(set(groups[fit]))
    if n_groups < 2:
        return grid[0], None
    splitter = GroupKFold(n_splits=min(folds, n_groups))
    fold_of = np.empty(len(fit), dtype=np.int64)
    for f, (_, held_rows) in enumerate(splitter.split(np.zeros((len(fit), 1)), labels[fit],
                                                      groups[fit])):
        fold_of[held_rows] = f
    sampled_fold = fold_of[np.searchsorted(fit, sampled)]
    jobs, where = [], []
    for f in range(int(fold_of.max()) + 1):
        rows = sampled_fold != f
        if len(set(labels[sampled[rows]])) < 2:
            continue
        for c, C in enumerate(grid):
            jobs.append((_fit(X[rows], labels[sampled[rows]], C, max_iter), fold_of == f))
            where.append(c)
    accs: list[list[float]] = [[] for _ in grid]
    for c, acc in zip(where, _score(features, fit, jobs, labels)):
        accs[c].append(acc)
    scores = [float(np.mean(a)) if a else -1.0 for a in accs]
    best = int(np.argmax(scores))
    return grid[best], (scores[best] if scores[best] >= 0 else None)


def probe_accuracy(*args, **kwargs) -> dict[str, dict]:
    """:func:`_probe_accuracy` with BLAS on one thread: the fits are small matrix products, and
    a second BLAS thread spinning on a core shared with other jobs made them 5x slower in CPU
    time (measured); the products come out the same."""
    # threadpoolctl limits the BLAS libraries loaded when it is entered: load scikit-learn's
    # and SciPy's first (a fresh process, the text probe's, has not loaded them yet)
    import scipy.optimize  # noqa: F401
    import sklearn.linear_model  # noqa: F401
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _probe_accuracy(*args, **kwargs)


def _probe_accuracy(features: np.ndarray | Features, rooms: Sequence[str | None],
                   splits: Sequence[str], groups: Sequence[str],
                   C: Sequence[float] = (0.01, 0.1, 1.0), folds: int = 3, max_iter: int = 300,
                   fit_split: str = "train", max_fit_nodes: int = 0, seed: int = 0
                   ) -> dict[str, dict]:
    """{split: {"accuracy": acc | None, "n": labelled nodes, "C": chosen C}} for every split
    (``fit_split`` included: its training accuracy), and ``<fit_split>_cv``: the grouped
    cross-validated accuracy inside ``fit_split`` at the chosen C (val-free comparison).
    ``max_fit_nodes`` caps the nodes every fit sees (a seeded sample, :func:`fit_subset`);
    accuracies are always over every labelled node."""
    grid = [C] if isinstance(C, (int, float)) else list(C)
    if not grid or not all(isinstance(c, (int, float)) and c > 0 for c in grid):
        raise ConfigError(f"tricl.probe.C must be a positive number or a list of them, got {C!r}",
                          path="params.yaml")
    if not isinstance(features, Features):
        features = Features(np.asarray(features))
    rooms_arr = np.array([r or "" for r in rooms], dtype=object).astype(str)
    splits_arr = np.asarray(splits, dtype=object)
    groups_arr = np.asarray(groups, dtype=object)
    labelled = rooms_arr != ""
    fit = np.flatnonzero(labelled & (splits_arr == fit_split))
    sampled = fit_subset(fit, max_fit_nodes, seed)
    classes = sorted(set(rooms_arr[fit]))
    model, chosen, cv_acc = None, None, None
    if len(classes) >= 2:
        X = features.take(sampled)
        chosen, cv_acc = choose_C(features, rooms_arr, groups_arr, fit, sampled, X, grid, folds,
                                  max_iter)
        model = _fit(X, rooms_arr[sampled], chosen, max_iter)
    split_names = sorted(set(splits_arr))
    every = np.flatnonzero(labelled)
    masks = [splits_arr[every] == split for split in split_names]
    scored = (_score(features, every, [(model, m) for m in masks], rooms_arr)
              if model is not None else [None] * len(masks))
    out: dict[str, dict] = {}
    for split, mask, acc in zip(split_names, masks, scored):
        n = int(mask.sum())
        if n == 0 or not classes:
            acc = None
        elif model is None:  # one room in train: the probe can only predict it
            acc = float(np.mean(rooms_arr[every[mask]] == classes[0]))
        out[split] = {"accuracy": None if acc is None else round(acc, 4), "n": n, "C": chosen}
    out[f"{fit_split}_cv"] = {"accuracy": None if cv_acc is None else round(cv_acc, 4),
                              "n": len(fit), "C": chosen}
    if len(sampled) < len(fit):  # capped: say how many nodes the fits saw
        out[f"{fit_split}_cv"]["fit_nodes"] = len(sampled)
    return out


class IndexedRows:
    """Rows ``ids[index]`` of ``table``: a node's text features without a per-node copy."""

    def __init__(self, table: np.ndarray, ids: np.ndarray):
        self.table, self.ids = table, ids

    def __getitem__(self, index: np.ndarray) -> np.ndarray:
        return self.table[self.ids[index]]


def text_probe(table: np.ndarray, node_ids: np.ndarray, rooms: Sequence[str | None],
               splits: Sequence[str], groups: Sequence[str], kw: dict) -> dict[str, dict]:
    """:func:`probe_accuracy` on the raw text features (row ``node_ids[i]`` of ``table`` for
    node i): the baseline every TriCL probe is read against. Top level, so that a second
    process can run it (:class:`gala_core.pipeline.tricl_encode.TextProbe`)."""
    return probe_accuracy(Features(IndexedRows(table, node_ids)), rooms, splits, groups, **kw)

