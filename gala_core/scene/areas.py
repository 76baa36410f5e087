"""Area labels of hyperedges: z_i = M(L_i; P), the part of the home a cluster of objects is in.

GaLa Step 1 names every hyperedge C_i by its members' labels L_i. The labeller reads the
labels only, never the attributes (``inroom kitchen`` would name the answer). Two backends:

- ``embedding`` (default, offline): all-MiniLM-L6-v2. Each distinct label l gets a distribution
  over the taxonomy's areas a,

      p(a | l) = (1 - alpha) * p_fit(a | l) + alpha * softmax_a(cos(e_l, e_anchor(a)) / T),

  where the anchor of an area is a phrase from conf ("things found in a kitchen") and p_fit is
  the area frequency of l's nearest labels (k neighbours, weights exp(cos / T_n)) among the
  objects of the fit split, whose areas come from their BDDL reference rooms. Without a fit
  split alpha is 1 (zero-shot). A hyperedge's score is the weighted mean member
  log-probability plus w_prior * log p(a) (area frequency of the fit split), and the
  confidence is the softmax of that score over the taxonomy (the posterior of the chosen
  area). A member's weight is 1 + w_support * s(l) + w_inf * (1 - H(p(. | l)) / log |A|):
  s(l) is the share of fit-split instances of l's nearest labels that hold their room
  themselves (their own ``inroom`` atom: furniture such as a countertop, which the small
  objects resting on it take their room from), the second term how peaked l's distribution
  is (both 0: a plain mean; conf/area_label/embedding.yaml's default, chosen on train, weighs
  support only).
- ``llm``: the paper's path, prompt P filled with the labels, parsed onto the taxonomy (or
  kept as free text), see :mod:`gala_core.scene.generative`.

The taxonomy also maps each area to the BDDL room names it covers; that mapping only serves
the accuracy check against the members' majority ``inroom`` room (:mod:`gala_core.scene.rooms`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gala_core.errors import ConfigError


@dataclass(frozen=True)
class AreaTaxonomy:
    """Areas in conf order and the BDDL rooms each one covers."""

    rooms_of: dict[str, tuple[str, ...]]

    @property
    def areas(self) -> list[str]:
        return list(self.rooms_of)

    @classmethod
    def from_cfg(cls, taxonomy: object, where: str) -> AreaTaxonomy:
        if not isinstance(taxonomy, dict) or not taxonomy:
            raise ConfigError(f"parameter '{where}.taxonomy' must map each area to its list of "
                              "BDDL rooms, e.g. {kitchen: [kitchen]}", path="params.yaml")
        out: dict[str, tuple[str, ...]] = {}
        for area, rooms in taxonomy.items():
            if isinstance(rooms, str):
                rooms = [rooms]
            if not isinstance(rooms, list) or not all(isinstance(r, str) for r in rooms):
                raise ConfigError(f"parameter '{where}.taxonomy.{area}' must be a list of room "
                                  f"names, got {rooms!r}", path="params.yaml")
            out[str(area)] = tuple(rooms)
        return cls(out)

    def area_of_room(self, room: str | None) -> str | None:
        for area, rooms in self.rooms_of.items():
            if room in rooms:
                return area
        return None

    def covers(self, area: str | None, room: str | None) -> bool:
        return area is not None and room is not None and room in self.rooms_of.get(area, ())


def labels_text(labels: Sequence[str]) -> str:
    """Distinct labels in first-seen order, joined: what a prompt P shows of L_i."""
    return ", ".join(dict.fromkeys(labels))


class EmbeddingAreaLabeller:
    """MiniLM label -> area distributions, optionally fitted on a split's reference rooms."""

    def __init__(self, taxonomy: AreaTaxonomy, embedder, anchor_template: str = "{area}",
                 temperature: float = 0.05, zero_shot_weight: float = 0.2, neighbours: int = 1,
                 neighbour_temperature: float = 0.05, prior_weight: float = 1.0,
                 support_weight: float = 0.0, informative_weight: float = 0.0):
        self.taxonomy, self.embedder = taxonomy, embedder
        self.support_weight, self.informative_weight = support_weight, informative_weight
        self.temperature, self.zero_shot_weight = temperature, zero_shot_weight
        self.neighbours, self.neighbour_temperature = neighbours, neighbour_temperature
        self.prior_weight = prior_weight
        anchors = [anchor_template.format(area=a.replace("_", " ")) for a in taxonomy.areas]
        # float64 from here on: float32 products and softmaxes differ in their last bits
        # between CPU kernel families, and the confidence is rounded to 6 decimals
        self.anchor_vecs = embedder.encode(anchors).astype(np.float64)
        self.fit_vecs: np.ndarray | None = None
        self.fit_dists: np.ndarray | None = None
        self.fit_support: np.ndarray | None = None
        self.log_prior = np.zeros(len(taxonomy.areas))
        self._label_cache: dict[str, tuple[np.ndarray, float]] = {}

    def fit(self, examples: Sequence[tuple[str, str]],
            holds_room: Sequence[bool] | None = None) -> EmbeddingAreaLabeller:
        """Learn p_fit(a | l), the area prior and s(l) from the fit split.

        Args:
            examples: (label, area) of every object of the fit split (areas from rooms).
            holds_room: per example, whether the object has its own ``inroom`` atom (None:
                unknown, s(l) = 0 for every label).
        """
        areas = self.taxonomy.areas
        index = {a: i for i, a in enumerate(areas)}
        if holds_room is not None and len(holds_room) != len(examples):
            raise ValueError(f"holds_room has {len(holds_room)} entries for {len(examples)} "
                             "examples")
        counts: dict[str, np.ndarray] = {}
        held: dict[str, int] = {}
        total = np.ones(len(areas))  # +1 smoothing: an area the split lacks stays possible
        for k, (label, area) in enumerate(examples):
            if area not in index:
                continue
            counts.setdefault(label, np.zeros(len(areas)))[index[area]] += 1
            held[label] = held.get(label, 0) + bool(holds_room is not None and holds_room[k])
            total[index[area]] += 1
        self._label_cache.clear()
        if not counts:
            self.fit_vecs = self.fit_dists = self.fit_support = None
            self.log_prior = np.zeros(len(areas))
            return self
        labels = sorted(counts)
        self.fit_vecs = self.embedder.encode(labels).astype(np.float64)
        self.fit_dists = np.stack([counts[lab] / counts[lab].sum() for lab in labels])
        self.fit_support = np.array([held[lab] / counts[lab].sum() for lab in labels])
        self.log_prior = np.log(total / total.sum())
        return self

    def label_log_probs(self, labels: Sequence[str]) -> np.ndarray:
        """(len(labels), n_areas) log p(a | l); each distinct label computed once."""
        new = sorted({lab for lab in labels if lab not in self._label_cache})
        if new:
            vecs = self.embedder.encode(new).astype(np.float64)
            logits = vecs @ self.anchor_vecs.T / self.temperature
            zero = np.exp(logits - logits.max(axis=1, keepdims=True))
            zero /= zero.sum(axis=1, keepdims=True)
            if self.fit_vecs is None:
                dist, support = zero, np.zeros(len(new))
            else:
                sims = vecs @ self.fit_vecs.T
                k = min(self.neighbours, sims.shape[1])
                top = np.argsort(-sims, axis=1, kind="stable")[:, :k]
                w = np.exp(np.take_along_axis(sims, top, axis=1) / self.neighbour_temperature)
                fitted = np.einsum("nk,nka->na", w, self.fit_dists[top]) / w.sum(1, keepdims=True)
                support = (w * self.fit_support[top]).sum(1) / w.sum(1)
                a = self.zero_shot_weight
                dist = (1 - a) * fitted + a * zero
            logp = np.log(np.clip(dist, 1e-6, None))
            weight = 1.0 + self.support_weight * support
            if self.informative_weight and dist.shape[1] > 1:
                p = np.clip(dist, 1e-12, None)
                entropy = -(p * np.log(p)).sum(1) / np.log(dist.shape[1])
                weight = weight + self.informative_weight * (1.0 - entropy)
            for lab, row, wt in zip(new, logp, weight):
                self._label_cache[lab] = (row, float(wt))
        if not labels:
            return np.zeros((0, len(self.taxonomy.areas)))
        return np.stack([self._label_cache[lab][0] for lab in labels])

    def member_weights(self, labels: Sequence[str]) -> np.ndarray:
        """Each label's weight in its hyperedge's score (1 when both weights are 0)."""
        self.label_log_probs(labels)
        return np.array([self._label_cache[lab][1] for lab in labels], dtype=np.float64)

    def label(self, member_labels: Sequence[Sequence[str]],
              progress: bool = False) -> list[tuple[str | None, float | None]]:
        """(area, confidence) per hyperedge; (None, None) for a hyperedge without members."""
        from tqdm import tqdm

        self.label_log_probs([lab for labels in member_labels for lab in labels])
        areas = self.taxonomy.areas
        out: list[tuple[str | None, float | None]] = []
        for labels in tqdm(member_labels, desc="area-label[embedding]", unit="hyperedge",
                           disable=not progress):
            if not labels:
                out.append((None, None))
                continue
            w = self.member_weights(labels)
            score = ((w[:, None] * self.label_log_probs(labels)).sum(axis=0) / w.sum()
                     + self.prior_weight * self.log_prior)
            post = np.exp(score - score.max())
            post /= post.sum()
            best = int(np.argmax(post))
            out.append((areas[best], float(round(post[best], 6))))
        return out


def area_accuracy(predicted: Sequence[str | None], rooms: Sequence[str | None],
                  taxonomy: AreaTaxonomy) -> dict:
    """Share of hyperedges with a reference room whose label maps onto that room."""
    pairs = [(a, r) for a, r in zip(predicted, rooms) if r is not None]
    correct = sum(taxonomy.covers(a, r) for a, r in pairs)
    return {"accuracy": round(correct / len(pairs), 4) if pairs else None, "n": len(pairs),
            "uncovered_rooms": sorted({r for _, r in pairs if taxonomy.area_of_room(r) is None})}


def object_accuracy(predicted: Sequence[str | None], member_rooms: Sequence[Sequence[str | None]],
                    taxonomy: AreaTaxonomy) -> dict:
    """Share of objects with a reference room whose hyperedge's label maps onto that room
    (each object read as G_k shows it: under its hyperedge's area)."""
    pairs = [(a, r) for a, rooms in zip(predicted, member_rooms) for r in rooms if r is not None]
    correct = sum(taxonomy.covers(a, r) for a, r in pairs)
    return {"accuracy": round(correct / len(pairs), 4) if pairs else None, "n": len(pairs)}
