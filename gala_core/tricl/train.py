"""Training TriCL on many small hypergraphs at once, encoding, and the checkpoint.

Every instance is its own hypergraph (objects, hyperedges, H). Training draws mini-batches of
``batch_size`` instances, collates each into one PyG ``Batch`` (block-diagonal H: node and
hyperedge indices are offset per graph), draws two views (:mod:`gala_core.tricl.views`) and
minimises L = L_n + α_g L_g + α_m L_m (:mod:`gala_core.tricl.losses`) with Adam. No Python
loop runs over graphs in the hot path; cost per epoch is linear in the number of instances for
a fixed batch size (the InfoNCE and membership matrices are per mini-batch).

Determinism: one seed drives the parameter init, the batch order and both views through
explicit generators; ``torch.use_deterministic_algorithms`` is on and the thread count is a
parameter (default 1), so a CPU run is bit-for-bit repeatable.

The checkpoint stores the state dict together with the parameters it was trained with
(:func:`trained_params`); :func:`load_checkpoint` refuses one whose parameters differ from
the current ones, naming each differing key, instead of encoding with a mismatched model.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch_geometric.data import Batch, Data
from tqdm import tqdm

from gala_core.errors import ConfigError, GalaError
from gala_core.tricl.losses import (
    LOSS_TERMS,
    group_loss,
    membership_loss,
    node_loss,
    tricl_loss,
)
from gala_core.tricl.models import TriCL
from gala_core.tricl.views import ViewParams, make_view

CHECKPOINT_FORMAT = 1
# keys of the tricl section that are not TrainParams fields (read by the tricl-encode stage)
TRICL_SECTIONS = ("texts", "knowledge", "probe", "train_splits", "text_model", "planner_dim",
                  "planner_fit_rows")


@dataclass(frozen=True, kw_only=True)
class TrainParams:
    layers: int
    node_skip: bool
    hidden_dim: int
    proj_dim: int
    losses: tuple[str, ...]
    tau_n: float
    tau_g: float
    tau_m: float
    alpha_g: float
    alpha_m: float
    epochs: int
    lr: float
    weight_decay: float
    batch_size: int
    seed: int
    untrained: bool  # True: never trained (Table 2's control row)
    text_residual: bool  # downstream w_i, d_j gain their frozen text input (encode)
    num_threads: int
    views: ViewParams

    @classmethod
    def from_dict(cls, cfg: dict) -> TrainParams:
        from gala_core.config import params_from

        if "losses" not in cfg:
            raise ConfigError("missing parameter 'tricl.losses'", path="params.yaml")
        losses = cfg["losses"]
        if isinstance(losses, str):
            losses = [losses]
        if not isinstance(losses, list) or not losses or any(t not in LOSS_TERMS for t in losses):
            raise ConfigError(f"tricl.losses must be a non-empty list of {', '.join(LOSS_TERMS)}"
                              f" (e.g. [g, m] for w/o L_n), got {losses!r}", path="params.yaml")
        # the sibling sections of tricl are read by the tricl-encode stage itself
        scalars = {k: v for k, v in cfg.items() if k not in ("losses", "views")}
        p = params_from(cls, scalars, "tricl", ignore=TRICL_SECTIONS, given={
            "losses": tuple(t for t in LOSS_TERMS if t in losses),
            "views": ViewParams.from_dict(cfg.get("views"))})
        for key in ("layers", "hidden_dim", "proj_dim", "batch_size", "num_threads"):
            if getattr(p, key) < 1:
                raise ConfigError(f"tricl.{key} must be >= 1, got {getattr(p, key)}",
                                  path="params.yaml")
        for key in ("tau_n", "tau_g", "tau_m", "lr"):
            if not getattr(p, key) > 0:
                raise ConfigError(f"tricl.{key} must be > 0, got {getattr(p, key)}",
                                  path="params.yaml")
        if p.epochs < 0:
            raise ConfigError(f"tricl.epochs must be >= 0, got {p.epochs}", path="params.yaml")
        return p


class HypergraphData(Data):
    """One instance: x (|V| x d) node text features, e_attr (|E| x d) hyperedge text features,
    hyperedge_index (2 x nnz) local (node, hyperedge) memberships."""

    def __inc__(self, key, value, *args, **kwargs):
        if key == "hyperedge_index":  # offset nodes by |V| and hyperedges by |E| per graph
            return torch.tensor([[self.x.size(0)], [self.e_attr.size(0)]])
        return super().__inc__(key, value, *args, **kwargs)


def make_graph(x: torch.Tensor, e_attr: torch.Tensor, hyperedge_index: torch.Tensor
               ) -> HypergraphData:
    return HypergraphData(x=x, e_attr=e_attr, hyperedge_index=hyperedge_index,
                          num_nodes=x.size(0), num_hyperedges=e_attr.size(0))


class IndexedGraphs(Sequence):
    """Instance hypergraphs whose features are rows of one table of distinct text embeddings.

    Instance k keeps only its node and hyperedge text ids and its incidence list; its
    :class:`HypergraphData` (x = ``table[node_ids[k]]``, the same float32 rows a graph built
    from the features would hold) is made when it is read, so a dataset costs a few integers
    per node and only the graphs of one mini-batch hold features.
    """

    def __init__(self, table: np.ndarray, node_ids: list[np.ndarray], edge_ids: list[np.ndarray],
                 pairs: list[np.ndarray]):
        self.table, self.node_ids, self.edge_ids, self.pairs = table, node_ids, edge_ids, pairs

    def __len__(self) -> int:
        return len(self.node_ids)

    def _graph(self, k: int) -> HypergraphData:
        index = torch.from_numpy(self.pairs[k]).reshape(-1, 2).T.contiguous()
        return make_graph(torch.from_numpy(self.table[self.node_ids[k]]),
                          torch.from_numpy(self.table[self.edge_ids[k]]), index)

    def __getitem__(self, key):
        if isinstance(key, slice):
            return [self._graph(k) for k in range(*key.indices(len(self)))]
        return self._graph(key)


def collate(graphs: Sequence[HypergraphData]) -> Batch:
    return Batch.from_data_list(list(graphs))


def edge_batch(batch: Batch) -> torch.Tensor:
    """Graph index of every hyperedge of a collated batch."""
    counts = torch.as_tensor(batch.num_hyperedges).reshape(-1)
    return torch.repeat_interleave(torch.arange(counts.numel()), counts)


@contextlib.contextmanager
def deterministic(num_threads: int):
    threads, det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(num_threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(det)


def loss_terms(model: TriCL, batch: Batch, p: TrainParams, generator: torch.Generator
               ) -> dict[str, torch.Tensor]:
    """L_n, L_g, L_m of one mini-batch over two fresh views (only the switched-on terms)."""
    views = [make_view(batch.x, batch.e_attr, batch.hyperedge_index, p.views, generator)
             for _ in range(2)]
    (_, _, z1, y1), (_, _, z2, y2) = (model(*v) for v in views)
    terms = {}
    if "n" in p.losses:
        terms["n"] = node_loss(z1, z2, p.tau_n)
    if "g" in p.losses:
        terms["g"] = group_loss(y1, y2, p.tau_g)
    if "m" in p.losses:
        terms["m"] = membership_loss(model.membership_scores(z1, y2),
                                     model.membership_scores(z2, y1),
                                     batch.hyperedge_index, p.tau_m)
    return terms


def build_model(in_dim: int, p: TrainParams) -> TriCL:
    torch.manual_seed(p.seed)
    return TriCL(in_dim, p.hidden_dim, p.proj_dim, p.layers, p.node_skip)


def train(graphs: Sequence[HypergraphData], in_dim: int, p: TrainParams,
          log_epoch: Callable[[int, dict[str, float]], None] | None = None,
          progress: bool = True) -> tuple[TriCL, list[dict[str, float]]]:
    """Train on ``graphs``; returns the model and the per-epoch mean of each loss term
    (``loss`` is L itself), weighted by the nodes of each mini-batch."""
    with deterministic(p.num_threads):
        model = build_model(in_dim, p)
        optimiser = torch.optim.Adam(model.parameters(), lr=p.lr, weight_decay=p.weight_decay)
        generator = torch.Generator().manual_seed(p.seed)
        history: list[dict[str, float]] = []
        model.train()
        if p.untrained:  # the control row of Table 2: the encoder stays at its seeded initialisation
            means = _epoch(model, graphs, list(range(len(graphs))), p, generator)
            if log_epoch is not None:
                log_epoch(0, means)
            return model, [means]
        bar = tqdm(range(p.epochs), desc="tricl-encode[train]", unit="epoch",
                   disable=not progress)
        for epoch in bar:
            order = torch.randperm(len(graphs), generator=generator).tolist()
            means = _epoch(model, graphs, order, p, generator, optimiser)
            history.append(means)
            if log_epoch is not None:
                log_epoch(epoch, means)
            if progress and means:
                bar.set_postfix(loss=f"{means['loss']:.4f}")
    return model, history


def _epoch(model: TriCL, graphs: Sequence[HypergraphData], order: list[int], p: TrainParams,
           generator: torch.Generator,
           optimiser: torch.optim.Optimizer | None = None) -> dict[str, float]:
    """One pass over ``graphs`` in ``order``, ``p.batch_size`` at a time: the mean of each loss
    term (``loss`` is L itself), weighted by the nodes of each mini-batch. With ``optimiser``
    every mini-batch takes a step; without one nothing is learnt (the control row's loss at
    initialisation)."""
    sums: dict[str, float] = {}
    weight = 0
    for start in range(0, len(order), p.batch_size):
        batch = collate([graphs[i] for i in order[start:start + p.batch_size]])
        with torch.set_grad_enabled(optimiser is not None):
            terms = loss_terms(model, batch, p, generator)
            loss = tricl_loss(terms, p.losses, p.alpha_g, p.alpha_m)
        if optimiser is not None:
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
        n = max(1, batch.x.size(0))
        weight += n
        for name, value in {**terms, "loss": loss}.items():
            sums[name] = sums.get(name, 0.0) + float(value.detach()) * n
    return {k: v / max(1, weight) for k, v in sums.items()}


@dataclass
class Encoded:
    """Per graph (input order): node embeddings w, hyperedge embeddings d, and the
    membership scores D(z_i, y_j) of every node against every hyperedge of the same graph."""

    nodes: list[torch.Tensor]
    hyperedges: list[torch.Tensor]
    membership: list[torch.Tensor]


def encode_chunks(model: TriCL, graphs: Sequence[HypergraphData], batch_size: int = 256,
                  num_threads: int = 1, text_residual: bool = False
                  ) -> Iterator[tuple[int, Encoded]]:
    """(index of the chunk's first graph, its :class:`Encoded`) for every ``batch_size`` graphs
    in order, embedded unmasked (eval mode): the caller keeps one chunk at a time, so memory
    follows ``batch_size``, not the number of graphs.

    ``text_residual`` (``tricl.text_residual``): the representations used downstream are
    w_i ⊕ E_θ(c_i) and d_j ⊕ E_θ(z_j), the encoder's output beside its own frozen text input,
    so that what the text knows survives whatever the contrastive objective discards (the
    paper's projection heads keep the losses off w, but on ActPlan-1K the trained w still
    carries less room information than the text: docs/step2-tricl.md). D reads z = g_φ(w)
    as trained; only what the probe and the planner read gains the text."""
    with torch.no_grad(), deterministic(num_threads):
        model.eval()
        for start in range(0, len(graphs), batch_size):
            chunk = graphs[start:start + batch_size]
            batch = collate(chunk)
            w, d, z, y = model(batch.x, batch.e_attr, batch.hyperedge_index)
            node_graph, hyperedge_graph = batch.batch, edge_batch(batch)
            out = Encoded([], [], [])
            for k in range(len(chunk)):
                nodes, edges = node_graph == k, hyperedge_graph == k
                out.nodes.append(torch.cat([w[nodes], batch.x[nodes]], dim=1) if text_residual
                                 else w[nodes])
                out.hyperedges.append(torch.cat([d[edges], batch.e_attr[edges]], dim=1)
                                      if text_residual else d[edges])
                out.membership.append(model.membership_scores(z[nodes], y[edges]))
            yield start, out


def encode(model: TriCL, graphs: Sequence[HypergraphData], batch_size: int = 256,
           num_threads: int = 1, text_residual: bool = False) -> Encoded:
    """Embed every graph unmasked (eval mode), ``batch_size`` graphs per forward pass
    (``text_residual``: :func:`encode_chunks`)."""
    out = Encoded([], [], [])
    for _, part in encode_chunks(model, graphs, batch_size, num_threads, text_residual):
        out.nodes += part.nodes
        out.hyperedges += part.hyperedges
        out.membership += part.membership
    return out


def trained_params(cfg: dict, text_model: str, in_dim: int) -> dict[str, Any]:
    """What a checkpoint must match: the ``tricl`` params that shape training (everything but
    the post-hoc ``knowledge`` and ``probe`` rules and the planner's projections), the text
    encoder and the input width."""
    kept = {k: v for k, v in sorted(cfg.items())
            if k not in ("knowledge", "probe", "planner_dim", "planner_fit_rows")}
    return {"tricl": kept, "text_model": text_model, "in_dim": in_dim}


def save_checkpoint(model: TriCL, params: dict[str, Any], dest: str | Path) -> None:
    from gala_core.data.io import atomic_path

    # torch.save names the zip's inner folder after the file it writes; saving to a buffer
    # keeps that name fixed, so the same weights give the same bytes (atomic tmp names vary)
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "params": params,
                "state_dict": model.state_dict()}, buffer)
    with atomic_path(dest) as tmp:
        tmp.write_bytes(buffer.getvalue())


def _differences(stored: Any, current: Any, prefix: str = "") -> list[str]:
    if isinstance(stored, dict) and isinstance(current, dict):
        out = []
        for key in sorted(set(stored) | set(current), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in stored or key not in current:
                out.append(f"{name} ({'absent' if key not in stored else stored[key]!r} in "
                           f"the checkpoint, {'absent' if key not in current else current[key]!r}"
                           " now)")
            else:
                out.extend(_differences(stored[key], current[key], name))
        return out
    return [] if stored == current else [f"{prefix} ({stored!r} in the checkpoint, "
                                         f"{current!r} now)"]


def read_checkpoint_file(path: str | Path,
                         missing: str = "checkpoint not found (train it with `dvc repro "
                                        "tricl-encode`)") -> dict[str, Any]:
    """The stored dict of a TriCL checkpoint (``format``, ``params``, ``state_dict``), read
    with ``weights_only``; a missing (``missing``: the message), unreadable or foreign file is
    a :class:`GalaError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise GalaError(missing, path=path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: torch raises many kinds
        raise GalaError(f"not a readable TriCL checkpoint ({type(exc).__name__}: {exc})",
                        path=path) from None
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise GalaError("not a TriCL checkpoint of this version (retrain with `dvc repro "
                        "tricl-encode`)", path=path)
    return blob


def load_checkpoint(path: str | Path, params: dict[str, Any]) -> TriCL:
    """The model of a checkpoint trained with exactly ``params`` (:func:`trained_params`)."""
    path = Path(path)
    blob = read_checkpoint_file(path)
    diff = _differences(blob["params"], params)
    if diff:
        raise GalaError("checkpoint was trained with other params: " + "; ".join(diff[:5])
                        + (f" (+{len(diff) - 5} more)" if len(diff) > 5 else "")
                        + "; set them back or retrain with `dvc repro tricl-encode`", path=path)
    tp = TrainParams.from_dict(params["tricl"])
    model = TriCL(params["in_dim"], tp.hidden_dim, tp.proj_dim, tp.layers, tp.node_skip)
    model.load_state_dict(blob["state_dict"])
    model.eval()
    return model
