"""Step 1 of GaLa: spatial clusters as hyperedges, G_F = (X, C), and incidence matrix H.

Objects of a sample are clustered with DBSCAN over their positions, D(P, eps, MinPts); each
cluster becomes a hyperedge. Positions are 3-D (x, y, z) when every object of the sample has a
height (ALFRED's real AI2-THOR positions, eps in metres), else 2-D. DBSCAN's noise points follow ``noise`` policy:
``singleton`` (each noise point becomes its own hyperedge, so every object is covered) or
``nearest`` (joins the cluster holding its nearest clustered object; singleton if none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gala_core.errors import ConfigError

NOISE_POLICIES = ("singleton", "nearest")


@dataclass(frozen=True, kw_only=True)
class ClusterParams:
    eps: float
    min_samples: int
    noise: str

    def __post_init__(self):
        if not self.eps > 0:
            raise ConfigError(f"cluster.eps must be > 0, got {self.eps!r}", path="params.yaml")
        if int(self.min_samples) < 1:
            raise ConfigError(f"cluster.min_samples must be >= 1, got {self.min_samples!r}",
                              path="params.yaml")
        if self.noise not in NOISE_POLICIES:
            raise ConfigError(f"cluster.noise must be one of {', '.join(NOISE_POLICIES)}, got "
                              f"{self.noise!r}", path="params.yaml")


def cluster_labels(xy: np.ndarray, params: ClusterParams) -> tuple[np.ndarray, np.ndarray]:
    """(hyperedge index per object, is-noise-singleton flag per object)."""
    from sklearn.cluster import DBSCAN

    n = len(xy)
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=bool)
    labels = DBSCAN(eps=params.eps, min_samples=int(params.min_samples)).fit(xy).labels_.copy()
    noise = labels == -1
    singleton = np.zeros(n, dtype=bool)
    clustered = np.flatnonzero(~noise)
    if params.noise == "nearest" and len(clustered):
        for i in np.flatnonzero(noise):
            d = np.linalg.norm(xy[clustered] - xy[i], axis=1)
            labels[i] = labels[clustered[int(np.argmin(d))]]  # argmin: first on ties
    else:
        next_label = labels.max() + 1 if len(clustered) else 0
        for i in np.flatnonzero(noise):
            labels[i] = next_label
            singleton[i] = True
            next_label += 1
    return labels, singleton


def build_hyperedges(sample_id: str, objects: list[dict], params: ClusterParams
                     ) -> tuple[list[dict], list[dict]]:
    """Hyperedge rows and incidence rows (weight 1) for one sample's objects (in order)."""
    # 3-D positions (ALFRED's real x, y, z in metres) when every object has a height; else the
    # 2-D layout / image plane.
    three_d = bool(objects) and all(o.get("z") is not None for o in objects)
    dims = 3 if three_d else 2
    xy = np.array([[o["x"], o["y"]] + ([o["z"]] if three_d else []) for o in objects],
                  dtype=float).reshape(-1, dims)
    labels, singleton = cluster_labels(xy, params)
    raw_noise = singleton.copy()
    # Renumber hyperedges by first member so ids do not depend on DBSCAN's internal order.
    order: dict[int, int] = {}
    for lab in labels:
        order.setdefault(int(lab), len(order))
    edges, incidence = [], []
    for lab, k in sorted(order.items(), key=lambda kv: kv[1]):
        members = [i for i in range(len(objects)) if labels[i] == lab]
        is_noise = bool(raw_noise[members[0]]) and len(members) == 1
        edge_id = f"{sample_id}#e{k}"
        edges.append({
            "sample_id": sample_id,
            "hyperedge_id": edge_id,
            "cluster": -1 if is_noise else int(k),
            "size": len(members),
            "centroid_x": float(xy[members, 0].mean()),
            "centroid_y": float(xy[members, 1].mean()),
            "centroid_z": float(xy[members, 2].mean()) if three_d else None,
            "member_ids": [objects[i]["object_id"] for i in members],
            "member_labels": [objects[i]["label"] for i in members],
            "is_noise": is_noise,
        })
        incidence.extend({"sample_id": sample_id, "object_id": objects[i]["object_id"],
                          "hyperedge_id": edge_id, "weight": 1.0} for i in members)
    return edges, incidence


def incidence_matrix(object_ids: list[str], hyperedge_ids: list[str],
                     incidence: list[dict]) -> np.ndarray:
    """Dense H (|X| x |C|) from incidence rows."""
    row = {o: i for i, o in enumerate(object_ids)}
    col = {e: j for j, e in enumerate(hyperedge_ids)}
    H = np.zeros((len(object_ids), len(hyperedge_ids)))
    for entry in incidence:
        H[row[entry["object_id"]], col[entry["hyperedge_id"]]] = entry["weight"]
    return H
