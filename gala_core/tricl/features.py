"""What TriCL hands the tiny planner: the projections of w_i and d_j and each instance's G_k
row (knowledge.parquet: the XML before and after refinement, D's memberships and the per-object
feature columns).

The projections are PCAs fitted on the fit split (:func:`fit_mask`) at ``tricl.planner_dim``
wide; tricl-encode fits them once and applies them to every split. Kept out of
``gala_core.pipeline`` so planning can build the same rows.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gala_core.errors import ConfigError

if TYPE_CHECKING:
    from gala_core.tricl.instances import Instances
    from gala_core.tricl.settings import TriclParams


def _no_features() -> dict:
    """The per-object columns of a G_k without objects."""
    return {"object_ids": [], "object_areas": [], "membership": [], "preferred_area": [],
            "preferred_score": [], "node_features": [], "area_features": []}


def empty_knowledge(inst: Instances, first: int, last: int) -> list[dict]:
    """Knowledge rows of the sample positions ``first`` .. ``last - 1``, which have no objects
    (excluded upstream): an empty G_k each."""
    from gala_core.tricl.knowledge import to_xml

    rows = []
    for sid in inst.inputs.sample_ids[first:last]:
        empty = to_xml(sid, [], [])
        rows.append({"sample_id": sid, "hypergraph_xml": empty, "knowledge_xml": empty,
                     "n_areas": 0, "n_moved": 0, "n_merged": 0, **_no_features()})
    return rows


class Projection:
    """A fitted PCA whose output is always ``dim`` wide: a fit split with fewer nodes or
    hyperedges than ``dim`` (a handful of detections) leaves the trailing columns zero, so the
    planner's feature block keeps the width ``tricl.planner_dim`` promises (all zero when there
    was nothing to fit)."""

    def __init__(self, pca, dim: int):
        self.pca, self.dim = pca, dim

    def transform(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], self.dim))
        if x.shape[0] and self.pca is not None:
            out[:, :self.pca.n_components_] = self.pca.transform(x.astype(np.float64))
        return out


def fit_projection(rows: np.ndarray, dim: int) -> Projection:
    """The PCA of ``rows`` (float64), at most ``dim`` components, as a ``dim``-wide
    :class:`Projection`."""
    from sklearn.decomposition import PCA

    if rows.shape[0] == 0:
        return Projection(None, dim)
    width = max(1, min(dim, rows.shape[0], rows.shape[1]))
    return Projection(PCA(n_components=width, svd_solver="full").fit(rows), dim)


def _edge_blocks(scenes: list):
    """(first row, d_j block) of every instance's hyperedges, in hyperedge order."""
    first = 0
    for sc in scenes:
        yield first, sc.hyperedge_emb
        first += len(sc.areas)


def fit_mask(splits: list[str], train_splits: list[str]) -> np.ndarray:
    """Which instances the planner's projections fit on: those of ``train_splits[0]``; when it
    has none, those of every ``tricl.train_splits`` split (what TriCL itself may see), never a
    split TriCL was not trained on (an empty train split must not fit the PCA on val).

    Raises:
        ConfigError: when no instance is in any of ``train_splits``.
    """
    fit = np.array([split == train_splits[0] for split in splits], dtype=bool)
    if not fit.any():
        fit = np.array([split in train_splits for split in splits], dtype=bool)
    if not fit.any():
        raise ConfigError(f"no instances in tricl.train_splits {train_splits} to fit the "
                          f"planner's projections on (splits present: {sorted(set(splits))})",
                          path="params.yaml")
    return fit


def fit_projections(inst: Instances, scenes: list, node_file: Path, p: TriclParams
                 ) -> tuple[Projection, Projection]:
    """PCA of the node embeddings w_i (read back from ``node_file``) and of the hyperedge
    embeddings d_j, each fitted on the instances of :func:`fit_mask`, on at most ``tricl.planner_fit_rows`` rows (a seeded sample, as the probe's cap): how
    TriCL's outputs reach the tiny planner (``tricl.planner_dim`` wide)."""
    from gala_core.tricl.probe import Features, fit_subset

    fit = fit_mask(inst.splits, p.train_splits)
    node_rows = np.flatnonzero(fit[inst.node_instance()])
    edge_rows = np.flatnonzero(np.repeat(fit, [len(sc.areas) for sc in scenes]))
    out = []
    for features, rows in ((Features(scan=lambda: scan_column(node_file, "node_emb")),
                            node_rows),
                           (Features(scan=lambda: _edge_blocks(scenes)), edge_rows)):
        sample = fit_subset(rows, p.planner_fit_rows, p.train.seed)
        out.append(fit_projection(features.take(sample) if len(sample) else np.zeros((0, 0)),
                                  p.planner_dim))
    return out[0], out[1]


class RowReader:
    """The rows of a fixed-size list column of a Parquet file in order, ``take(n)`` at a time
    (one batch of the file held at once)."""

    def __init__(self, path: Path, column: str):
        self._blocks = scan_column(path, column)
        self._rest: np.ndarray | None = None

    def take(self, n: int) -> np.ndarray:
        parts, have = [], 0
        while have < n:
            if self._rest is None or not len(self._rest):
                self._rest = next(self._blocks)[1]
            part = self._rest[:n - have]
            self._rest = self._rest[n - have:]
            parts.append(part)
            have += len(part)
        return np.concatenate(parts) if parts else np.zeros((0, 0), np.float32)


def object_nodes(objs: list[dict], flags: np.ndarray, readable: bool) -> list:
    """The XML's object nodes: each attribute readable, with its counterfactual flag."""
    from gala_core.tricl.knowledge import ObjectNode
    from gala_core.tricl.texts import readable_attribute

    nodes, f = [], 0
    for o in objs:
        attrs = o["attributes"]
        nodes.append(ObjectNode(o["object_id"], o["label"], tuple(
            (readable_attribute(a, readable), bool(flag))
            for a, flag in zip(attrs, flags[f:f + len(attrs)]))))
        f += len(attrs)
    return nodes


def _area_features(area_of: dict, edge_f: np.ndarray, n_objects: int, dim: int
                   ) -> list[list[float]]:
    """Per object, the mean projected d_j over the parts of its G_k area (zeros for an object in
    no area), worked out once per area."""
    of_area = {id(a): np.round(edge_f[a.parts].mean(axis=0), 5).astype(np.float32).tolist()
               for a in {id(a): a for a in area_of.values()}.values()}
    return [list(of_area[id(area_of[i])]) if i in area_of else [0.0] * dim
            for i in range(n_objects)]


def knowledge_row(sid: str, nodes: list, sc, w: np.ndarray, rule,
                  projections: tuple[Projection, Projection]) -> tuple[dict, Any]:
    """One instance's knowledge row (its XML before and after refinement, G_k's with D's
    memberships, and per object the features the tiny planner reads) and its refinement."""
    from gala_core.tricl.knowledge import memberships, refine, to_xml

    node_pca, edge_pca = projections
    dim = node_pca.dim
    result = refine(sc.n_objects, sc.areas, sc.scores, sc.hyperedge_emb, rule)
    member = memberships(sc.n_objects, result.areas, sc.scores)
    area_of = {i: a for a in result.areas for i in a.members}
    node_f = node_pca.transform(w)
    edge_f = edge_pca.transform(sc.hyperedge_emb)  # (0, dim) for an instance without areas
    features = {"object_ids": [node.object_id for node in nodes],
                "object_areas": [area_of[i].area_id if i in area_of else None
                                 for i in range(sc.n_objects)],
                "membership": [m.own if m else None for m in member],
                "preferred_area": [m.preferred if m else None for m in member],
                "preferred_score": [m.preferred_score if m else None for m in member],
                "node_features": np.round(node_f, 5).astype(np.float32).tolist(),
                "area_features": _area_features(area_of, edge_f, sc.n_objects, dim)}
    row = {"sample_id": sid, "hypergraph_xml": to_xml(sid, nodes, sc.areas),
           "knowledge_xml": to_xml(sid, nodes, result.areas, member),
           "n_areas": len(result.areas), "n_moved": result.n_moved,
           "n_merged": result.n_merged, **features}
    return row, result


def scan_column(path: Path, column: str, batch_rows: int = 16384):
    """(first row, float32 block) of a fixed-size list column, one batch at a time."""
    import pyarrow.parquet as pq

    first = 0
    for batch in pq.ParquetFile(path).iter_batches(batch_size=batch_rows, columns=[column]):
        values = batch.column(0)
        block = values.flatten().to_numpy().reshape(len(values), -1)
        yield first, block
        first += len(values)
