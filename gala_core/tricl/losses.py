"""TriCL's three contrastive losses (Lee & Shin, AAAI 2023), as the paper writes them.

Notation: view k ∈ {1, 2}; z_i^(k) = g_φ(w_i^(k)) node projections, y_j^(k) = g_ψ(d_j^(k))
hyperedge projections; s(a, b) = aᵀb / (‖a‖ ‖b‖) the cosine similarity; D the bilinear
discriminator D(z, y) = sigmoid(zᵀ W y + b); H the incidence of the (mini-batch) hypergraph
with |H| memberships. A mini-batch of instance hypergraphs is their disjoint union, itself a
hypergraph, so "all nodes" / "all hyperedges" below are those of the mini-batch.

Node level (L_n), a symmetrised InfoNCE with inter-view negatives:

    ℓ_n(z_i^(1), z_i^(2)) = -log  exp(s(z_i^(1), z_i^(2)) / τ_n)
                                  / Σ_{k=1}^{|V|} exp(s(z_i^(1), z_k^(2)) / τ_n)
    L_n = 1 / (2|V|) Σ_i [ ℓ_n(z_i^(1), z_i^(2)) + ℓ_n(z_i^(2), z_i^(1)) ]

Group level (L_g): the same over hyperedges, y_j and τ_g (self-loop hyperedges excluded).

Membership level (L_m): node i of one view against the hyperedges of the other; the positive
is a hyperedge j that contains i (h_ij = 1), the negatives N_i^- = {k : h_ik = 0} every
hyperedge that does not contain i:

    ℓ_m(z_i, y_j) = -log  exp(D(z_i, y_j) / τ_m)
                          / ( exp(D(z_i, y_j) / τ_m) + Σ_{k ∈ N_i^-} exp(D(z_i, y_k) / τ_m) )
    L_m = 1 / (2|H|) Σ_{(i, j): h_ij = 1} [ ℓ_m(z_i^(1), y_j^(2)) + ℓ_m(z_i^(2), y_j^(1)) ]

(TriCL's reference code samples one negative per membership; we sum over all of N_i^- as the
equation does, which is deterministic and costs one |V| x |E| matrix per mini-batch.)

Objective: L = L_n + α_g L_g + α_m L_m, each term switched by ``tricl.losses``. Every term
over an empty set (no hyperedge, no membership) is 0 with a zero gradient, never NaN; all
log-ratios go through logsumexp so that τ = 0.07 does not overflow.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

LOSS_TERMS = ("n", "g", "m")


def _zero(t: torch.Tensor) -> torch.Tensor:
    return t.sum() * 0.0  # keeps the autograd graph, gradient exactly 0


def _symmetric_info_nce(a: torch.Tensor, b: torch.Tensor, tau: float) -> torch.Tensor:
    """1/(2N) Σ_i [ℓ(a_i, b_i) + ℓ(b_i, a_i)], ℓ(a_i, b_i) = -log exp(s(a_i,b_i)/τ) /
    Σ_k exp(s(a_i,b_k)/τ). S[i, k] = s(a_i, b_k)/τ serves both directions: ℓ(a_i, b_i) reads
    row i of S, ℓ(b_i, a_i) column i (s is symmetric), so S is computed once."""
    logits = F.normalize(a, dim=1) @ F.normalize(b, dim=1).T / tau
    diagonal = logits.diagonal()
    forward = torch.logsumexp(logits, dim=1) - diagonal
    backward = torch.logsumexp(logits, dim=0) - diagonal
    return 0.5 * (forward.mean() + backward.mean())


def node_loss(z1: torch.Tensor, z2: torch.Tensor, tau_n: float) -> torch.Tensor:
    """L_n = 1/(2|V|) Σ_i [ℓ_n(z_i^(1), z_i^(2)) + ℓ_n(z_i^(2), z_i^(1))] (module docstring)."""
    if z1.size(0) == 0:
        return _zero(z1)
    return _symmetric_info_nce(z1, z2, tau_n)


def group_loss(y1: torch.Tensor, y2: torch.Tensor, tau_g: float) -> torch.Tensor:
    """L_g = 1/(2|E|) Σ_j [ℓ_g(y_j^(1), y_j^(2)) + ℓ_g(y_j^(2), y_j^(1))], ℓ_g as ℓ_n with τ_g."""
    if y1.size(0) == 0:
        return _zero(y1)
    return _symmetric_info_nce(y1, y2, tau_g)


def _membership_term(scores: torch.Tensor, hyperedge_index: torch.Tensor, tau: float
                     ) -> torch.Tensor:
    """Mean over memberships (i, j) of ℓ_m with D-scores ``scores`` (|V| x |E|)."""
    node, edge = hyperedge_index[0], hyperedge_index[1]
    logits = scores / tau
    member = torch.zeros_like(scores, dtype=torch.bool)
    member[node, edge] = True
    has_negative = (~member).any(dim=1)
    # logsumexp over N_i^-; rows without negatives are -inf (ℓ_m = 0) without NaN gradients
    masked = logits.masked_fill(member, float("-inf"))
    safe = torch.where(has_negative[:, None], masked, torch.zeros_like(masked))
    negatives = torch.where(has_negative, torch.logsumexp(safe, dim=1),
                            torch.full_like(has_negative, float("-inf"), dtype=logits.dtype))
    positive = logits[node, edge]
    return (torch.logaddexp(positive, negatives[node]) - positive).mean()


def membership_loss(scores_12: torch.Tensor, scores_21: torch.Tensor,
                    hyperedge_index: torch.Tensor, tau_m: float) -> torch.Tensor:
    """L_m (module docstring). ``scores_12[i, j] = D(z_i^(1), y_j^(2))``, ``scores_21[i, j] =
    D(z_i^(2), y_j^(1))``; ``hyperedge_index`` (2, |H|) lists the memberships of H."""
    if hyperedge_index.size(1) == 0:
        return _zero(scores_12) + _zero(scores_21)
    return 0.5 * (_membership_term(scores_12, hyperedge_index, tau_m)
                  + _membership_term(scores_21, hyperedge_index, tau_m))


def tricl_loss(terms: dict[str, torch.Tensor], losses: tuple[str, ...], alpha_g: float,
               alpha_m: float) -> torch.Tensor:
    """L = L_n + α_g L_g + α_m L_m over the switched-on terms of ``losses``."""
    weight = {"n": 1.0, "g": alpha_g, "m": alpha_m}
    total = None
    for name in losses:
        part = weight[name] * terms[name]
        total = part if total is None else total + part
    if total is None:
        raise ValueError("tricl.losses must switch on at least one of n, g, m")
    return total
