"""TriCL's model: hypergraph encoder f_θ, projection heads g_φ and g_ψ, discriminator D.

- Encoder: ``layers`` :class:`~gala_core.tricl.layers.HypergraphLayer` layers (paper: 2),
  σ = PReLU between layers, self-loop hyperedges added once per forward pass; ``node_skip``
  gives every layer a root weight on the node's own input (GaLa's addition, off in the paper). Its outputs are
  the node embeddings w_i = f_θ(X, Z, H)_i and hyperedge embeddings d_j, the representations
  used downstream (probe, G_k), as in TriCL.
- Projection heads (two-layer MLPs with ELU): z_i = g_φ(w_i) for nodes, y_j = g_ψ(d_j) for
  hyperedges; the losses act on these.
- Discriminator: bilinear D(z, y) = sigmoid(zᵀ W y + b) (``nn.Bilinear``), the membership
  score of node i in hyperedge j; :meth:`TriCL.membership_scores` gives the |V| x |E| matrix.
"""

from __future__ import annotations

import torch
from torch import nn

from gala_core.tricl.layers import HypergraphLayer, add_self_loops


class HypergraphEncoder(nn.Module):
    def __init__(self, in_dim: int, hidden_dim: int, layers: int, node_skip: bool = False):
        super().__init__()
        dims = [in_dim] + [hidden_dim] * layers
        self.layers = nn.ModuleList(
            HypergraphLayer(dims[k], dims[k], hidden_dim, dims[k + 1], node_skip)
            for k in range(layers))
        self.acts = nn.ModuleList(nn.PReLU() for _ in range(layers))

    def forward(self, x: torch.Tensor, e_attr: torch.Tensor, hyperedge_index: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(w: |V| x hidden, d: |E| x hidden) for the real hyperedges ``e_attr`` describes."""
        num_nodes, num_edges = x.size(0), e_attr.size(0)
        index, total = add_self_loops(hyperedge_index, num_nodes, num_edges)
        # self-loop hyperedges have no text: zero features
        e = torch.cat([e_attr, e_attr.new_zeros(total - num_edges, e_attr.size(1))])
        for k, (layer, act) in enumerate(zip(self.layers, self.acts)):
            x, e = layer(x, e, index, nonzero_edges=num_edges if k == 0 else None)
            x = act(x)
        return x, e[:num_edges]


class ProjectionHead(nn.Module):
    """g(h) = W_2 ELU(W_1 h + b_1) + b_2."""

    def __init__(self, in_dim: int, dim: int):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(in_dim, dim), nn.Linear(dim, dim)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.fc2(nn.functional.elu(self.fc1(h)))


class TriCL(nn.Module):
    def __init__(self, in_dim: int, hidden_dim: int = 512, proj_dim: int = 512, layers: int = 2,
                 node_skip: bool = False):
        super().__init__()
        if layers < 1:
            raise ValueError("TriCL needs at least one encoder layer")
        self.encoder = HypergraphEncoder(in_dim, hidden_dim, layers, node_skip)
        self.node_head = ProjectionHead(hidden_dim, proj_dim)   # g_φ
        self.edge_head = ProjectionHead(hidden_dim, proj_dim)   # g_ψ
        self.disc = nn.Bilinear(proj_dim, proj_dim, 1)         # D

    def forward(self, x, e_attr, hyperedge_index):
        """(w, d, z = g_φ(w), y = g_ψ(d))."""
        w, d = self.encoder(x, e_attr, hyperedge_index)
        return w, d, self.node_head(w), self.edge_head(d)

    def membership_logits(self, z: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """zᵀ W y + b for every (node, hyperedge) pair: |V| x |E|, without a Python loop."""
        return (z @ self.disc.weight[0]) @ y.T + self.disc.bias

    def membership_scores(self, z: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """D(z_i, y_j) = sigmoid(z_iᵀ W y_j + b) for every pair: |V| x |E|."""
        return torch.sigmoid(self.membership_logits(z, y))
