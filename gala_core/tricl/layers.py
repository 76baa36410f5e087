"""Hypergraph message passing node -> hyperedge -> node (TriCL's encoder layer), on PyG scatter.

One layer l maps node features X^(l-1) and hyperedge features E^(l-1) to

    E^(l) = σ( D_e^-1 H^T X^(l-1) Θ_v + E^(l-1) Θ_z + b_e )      (node -> hyperedge)
    X^(l) = D_v^-1 H E^(l) Θ_e + b_v                              (hyperedge -> node)

with H the |V| x |E| incidence, D_v and D_e the node and hyperedge degrees (mean aggregation,
as TriCL's ``ProposedConv``), σ a PReLU. With ``node_skip`` (``tricl.node_skip``) the node
output also gets the node's own input through a root weight, as GraphConv's ``lin_root``:

    X^(l) = D_v^-1 H E^(l) Θ_e + X^(l-1) Θ_s + b_v                (node_skip)

Without it the node's own text reaches X^(l) only through its self-loop hyperedge, averaged
with every area it belongs to, so what the text states about the object itself (its
``inroom``) is diluted by its neighbours'. The E^(l-1) Θ_z term is GaLa's addition to TriCL:
hyperedges carry their own text (the area label z_j), so E^(0) is E_θ(z_j) and a hyperedge
that lost all its members in a masked view still has a signal. The encoder applies σ to X^(l)
between layers (:mod:`gala_core.tricl.models`).

Self-loops (:func:`add_self_loops`): every node also belongs to a singleton hyperedge of its
own, appended after the real ones with zero text features, so that D_v >= 1 and a lone node,
or a node of a graph without hyperedges, keeps its own signal.

Both aggregations are ``torch_geometric.utils.scatter(reduce="mean")`` over the incidence
list, so a layer costs O(nnz(H) d + (|V| + |E|) d^2): linear in the incidences.
"""

from __future__ import annotations

import torch
from torch import nn
from torch_geometric.utils import scatter


def add_self_loops(hyperedge_index: torch.Tensor, num_nodes: int, num_edges: int
                   ) -> tuple[torch.Tensor, int]:
    """Append hyperedge ``num_edges + i`` = {i} for every node i; returns (index, |E| + |V|)."""
    nodes = torch.arange(num_nodes, dtype=hyperedge_index.dtype, device=hyperedge_index.device)
    loops = torch.stack([nodes, nodes + num_edges])
    return torch.cat([hyperedge_index, loops], dim=1), num_edges + num_nodes


class HypergraphLayer(nn.Module):
    """One node -> hyperedge -> node layer (equations in the module docstring)."""

    def __init__(self, node_in: int, edge_in: int, hidden: int, out: int,
                 node_skip: bool = False):
        super().__init__()
        self.node_to_edge = nn.Linear(node_in, hidden)          # Θ_v, b_e
        self.edge_self = nn.Linear(edge_in, hidden, bias=False)  # Θ_z
        self.edge_to_node = nn.Linear(hidden, out)               # Θ_e, b_v
        self.node_self = nn.Linear(node_in, out, bias=False) if node_skip else None  # Θ_s
        self.edge_act = nn.PReLU()

    def forward(self, x: torch.Tensor, e: torch.Tensor, hyperedge_index: torch.Tensor,
                nonzero_edges: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (|V|, node_in); e: (|E|, edge_in) incl. self-loops; index: (2, nnz) node, edge.
        ``nonzero_edges``: rows of ``e`` after this many are known to be zero (the self-loops'
        missing text in the first layer), so E Θ_z skips them."""
        node, edge = hyperedge_index[0], hyperedge_index[1]
        messages = self.node_to_edge(x)[node]
        pooled = scatter(messages, edge, dim=0, dim_size=e.size(0), reduce="mean")
        # a hyperedge with no member (all its incidences masked) still gets b_e from the Linear
        has_member = scatter(torch.ones_like(edge, dtype=x.dtype), edge, dim=0,
                             dim_size=e.size(0), reduce="sum") > 0
        bias = self.node_to_edge.bias.expand_as(pooled)
        pooled = torch.where(has_member[:, None], pooled, bias)
        if nonzero_edges is None or nonzero_edges >= e.size(0):
            own = self.edge_self(e)
        else:
            real = self.edge_self(e[:nonzero_edges])
            own = torch.cat([real, real.new_zeros(e.size(0) - nonzero_edges, real.size(1))])
        e_out = self.edge_act(pooled + own)
        # D_v^-1 H (E Θ_e + b_v) = (D_v^-1 H E) Θ_e + b_v: aggregate first, so the matmul
        # runs over |V| rows instead of |E| + |V| (every node has a self-loop, D_v >= 1)
        x_out = self.edge_to_node(scatter(e_out[edge], node, dim=0, dim_size=x.size(0),
                                          reduce="mean"))
        if self.node_self is not None:
            x_out = x_out + self.node_self(x)
        return x_out, e_out
