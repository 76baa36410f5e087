"""D's membership scores with the node's own incidence hidden: does D predict, or look up?

Unmasked, a node's own hyperedge is part of its input (z_i aggregates it) and the hyperedge's
input holds the node (y_j aggregates its members), so D(z_i, y_j) can read membership off the
incidence it is asked about: members score about 0.9 and no refinement rule moves a node.
:func:`masked_scores` removes node i's incidences from the graph before D reads it, so z_i and
every y_j of its scene are computed without them (the node keeps its self-loop: its own text),
and D must place the node from its text and the rest of the scene. :func:`membership_auroc`
scores how well that ranks a node's true hyperedges above the others of its scene.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch


def masked_scores(model, graph, batch_rows: int = 4096) -> np.ndarray:
    """(|V|, |E|) D(z_i, y_j) of one instance, row i from the graph without node i's
    incidences (one copy of the graph per node, batched; eval mode, no gradient).

    Args:
        model: a :class:`~gala_core.tricl.models.TriCL`.
        graph: the instance's :class:`~gala_core.tricl.train.HypergraphData`.
        batch_rows (int): node rows per forward pass (copies x nodes), which bounds memory.
    """
    from gala_core.tricl.train import collate, make_graph

    n, m = graph.x.size(0), graph.e_attr.size(0)
    out = np.zeros((n, m), dtype=np.float32)
    if n == 0 or m == 0:
        return out
    index = graph.hyperedge_index
    per_pass = max(1, batch_rows // n)
    model.eval()
    with torch.no_grad():
        for start in range(0, n, per_pass):
            nodes = range(start, min(n, start + per_pass))
            copies = [make_graph(graph.x, graph.e_attr, index[:, index[0] != i]) for i in nodes]
            batch = collate(copies)
            _, _, z, y = model(batch.x, batch.e_attr, batch.hyperedge_index)
            for c, i in enumerate(nodes):
                zi = z[c * n + i].unsqueeze(0)
                out[i] = model.membership_scores(zi, y[c * m:(c + 1) * m])[0].numpy()
    return out


def unmasked_scores(model, graph) -> np.ndarray:
    """(|V|, |E|) D(z_i, y_j) of one instance as tricl-encode scores it (nothing hidden)."""
    model.eval()
    with torch.no_grad():
        _, _, z, y = model(graph.x, graph.e_attr, graph.hyperedge_index)
        return model.membership_scores(z, y).numpy()


def text_scores(graph) -> np.ndarray:
    """(|V|, |E|) cosine of the node's text embedding and the hyperedge's (its area label):
    the baseline a D that predicts should beat."""
    x, e = graph.x.double(), graph.e_attr.double()
    x = x / x.norm(dim=1, keepdim=True).clamp(min=1e-12)
    e = e / e.norm(dim=1, keepdim=True).clamp(min=1e-12)
    return (x @ e.T).numpy()


def member_text_scores(graph) -> np.ndarray:
    """(|V|, |E|) cosine of the node's text embedding and the mean text embedding of the
    hyperedge's other members and its label (node i left out of every hyperedge it is in): a
    text-only baseline that sees what masked D sees, the rest of the scene."""
    x, e = graph.x.double(), graph.e_attr.double()
    member = torch.from_numpy(members_of(graph)).double()  # (|V|, |E|)
    sums = member.T @ x + e  # (|E|, d): members' texts and the label's
    counts = member.sum(0) + 1.0
    # without node i: subtract its own row where it is a member
    others = (sums.unsqueeze(0) - member.unsqueeze(-1) * x.unsqueeze(1)) \
        / (counts - member).unsqueeze(-1)  # (|V|, |E|, d)
    xn = x / x.norm(dim=1, keepdim=True).clamp(min=1e-12)
    on = others / others.norm(dim=2, keepdim=True).clamp(min=1e-12)
    return torch.einsum("vd,ved->ve", xn, on).numpy()


def membership_auroc(scores: Sequence[np.ndarray], members: Sequence[np.ndarray]) -> dict:
    """How well ``scores`` rank each node's own hyperedges above the other hyperedges of its
    scene, over the nodes that have at least one of each.

    Returns:
        dict: ``auroc`` (sklearn's roc_auc_score over those nodes' (node, hyperedge) pairs,
        member = positive), ``node_auroc`` (the mean over nodes of each node's own AUROC: the
        chance its true hyperedge outranks a random other one of its scene), ``top1`` (share of
        those nodes whose best-scored hyperedge is one of theirs), ``nodes`` and ``pairs``.
    """
    from sklearn.metrics import roc_auc_score

    labels, values, per_node, top1 = [], [], [], []
    for s, member in zip(scores, members):
        for row, own in zip(s, member):
            if not own.any() or own.all():
                continue  # nothing to rank against (one hyperedge, or in all of them)
            labels.append(own)
            values.append(row)
            per_node.append(roc_auc_score(own, row))
            top1.append(bool(own[int(np.argmax(row))]))
    if not labels:
        return {"auroc": None, "node_auroc": None, "top1": None, "nodes": 0, "pairs": 0}
    y, v = np.concatenate(labels), np.concatenate(values)
    return {"auroc": round(float(roc_auc_score(y, v)), 4),
            "node_auroc": round(float(np.mean(per_node)), 4),
            "top1": round(float(np.mean(top1)), 4), "nodes": len(per_node), "pairs": int(len(y))}


def members_of(graph) -> np.ndarray:
    """(|V|, |E|) bool incidence of one instance."""
    n, m = graph.x.size(0), graph.e_attr.size(0)
    out = np.zeros((n, m), dtype=bool)
    index = graph.hyperedge_index.numpy()
    out[index[0], index[1]] = True
    return out
