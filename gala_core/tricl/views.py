"""The two stochastic views of TriCL: feature masks and H^(k) = M^(k) ⊙ H.

View k of a hypergraph is (X ⊙ Mask_v^(k), Z ⊙ Mask_e^(k), H^(k)):

- **Feature masking after encoding.** The texts c_i and z_j are encoded once by the frozen E_θ
  (:mod:`gala_core.tricl.texts`); a view masks *features*, not tokens: one Bernoulli mask per
  feature dimension, m_d ~ Bernoulli(1 - rate), shared by every row, zeroes whole columns of
  X (rate ``node_feature_mask``) and of the hyperedge text features Z (rate
  ``hyperedge_feature_mask``), as TriCL's feature masking does. Masking tokens before encoding
  would re-run E_θ on every view of every epoch for the same augmentation family.
- **Membership masking.** H^(k) = M^(k) ⊙ H with M^(k)_ij ~ Bernoulli(1 - ``incidence_mask``)
  drawn per incidence (non-zero of H). Self-loop hyperedges are added after masking
  (:func:`gala_core.tricl.layers.add_self_loops`), so no node loses its own signal.

Every draw comes from an explicit ``torch.Generator`` so that a seed fixes both views.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gala_core.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class ViewParams:
    node_feature_mask: float
    hyperedge_feature_mask: float
    incidence_mask: float

    @classmethod
    def from_dict(cls, cfg: dict) -> ViewParams:
        from gala_core.config import params_from

        p = params_from(cls, cfg, "tricl.views")
        for name in cls.__dataclass_fields__:
            if not 0.0 <= getattr(p, name) < 1.0:
                raise ConfigError(f"tricl.views.{name} must be in [0, 1), got "
                                  f"{getattr(p, name)!r}", path="params.yaml")
        return p


def mask_features(x: torch.Tensor, rate: float, generator: torch.Generator) -> torch.Tensor:
    """X ⊙ Mask: zero each feature column with probability ``rate`` (same columns all rows)."""
    if rate <= 0 or x.size(1) == 0:
        return x
    keep = torch.rand(x.size(1), generator=generator) >= rate
    return x * keep.to(x.dtype)


def mask_incidence(hyperedge_index: torch.Tensor, rate: float, generator: torch.Generator
                   ) -> torch.Tensor:
    """The incidences kept by M ⊙ H: each dropped with probability ``rate``."""
    if rate <= 0 or hyperedge_index.size(1) == 0:
        return hyperedge_index
    keep = torch.rand(hyperedge_index.size(1), generator=generator) >= rate
    return hyperedge_index[:, keep]


def make_view(x: torch.Tensor, e_attr: torch.Tensor, hyperedge_index: torch.Tensor,
              p: ViewParams, generator: torch.Generator
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(masked X, masked Z, H^(k) as an incidence list) for one view."""
    return (mask_features(x, p.node_feature_mask, generator),
            mask_features(e_attr, p.hyperedge_feature_mask, generator),
            mask_incidence(hyperedge_index, p.incidence_mask, generator))
