"""Node texts c_i and hyperedge texts z_j: what the frozen text encoder E_θ reads.

A node (object) is described by its label and its attributes, each attribute flagged
counterfactual when Step 1's score r_j reaches ``counterfactual_threshold``:

    c_i = label ⊕ a_1 ⊕ ... ⊕ a_k,   a_j = attribute template, or the counterfactual template
                                            when r_j >= threshold

(⊕ is ``separator``). A hyperedge (area) is described by its area label z_j through the
``hyperedge`` template; a hyperedge whose label is missing (null, unparsable) gets
``missing_area``, possibly the empty string, which the encoder handles like any other text.
Relations that name an instance (``ontop table.n.02_1``) are written with the instance's
readable label (``ontop table``) when ``readable_relations`` is set: the synset suffix carries
nothing a sentence encoder can use. All templates live in ``conf/tricl/default.yaml``.

Each distinct text is encoded once (:func:`encode_distinct`): many objects share a text, and
E_θ is frozen, so its output is an input feature, never recomputed during training. The stage
keeps that table between runs (:class:`CachedEncoder`), keyed on the model's bytes and the
texts, so a rerun on the same texts never loads the model.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gala_core.data.bddl import category_label, instance_category
from gala_core.embeddings import model_fingerprint  # noqa: F401 - the stage's cache key
from gala_core.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class TextParams:
    attribute: str
    counterfactual_attribute: str
    separator: str
    counterfactual_threshold: float
    hyperedge: str
    missing_area: str
    readable_relations: bool

    @classmethod
    def from_dict(cls, cfg: dict) -> TextParams:
        from gala_core.config import params_from

        p = params_from(cls, cfg, "tricl.texts")
        for name, field in (("attribute", "{attribute}"),
                            ("counterfactual_attribute", "{attribute}"), ("hyperedge", "{area}")):
            if field not in getattr(p, name):
                raise ConfigError(f"tricl.texts.{name} must contain {field}, got "
                                  f"{getattr(p, name)!r}", path="params.yaml")
        if not 0.0 <= float(p.counterfactual_threshold) <= 1.0:
            raise ConfigError("tricl.texts.counterfactual_threshold must be in [0, 1], got "
                              f"{p.counterfactual_threshold!r}", path="params.yaml")
        return p


def readable_attribute(attribute: str, readable_relations: bool = True) -> str:
    """``ontop table.n.02_1`` -> ``ontop table``; states (``burnt``, ``not open``) unchanged."""
    if not readable_relations:
        return attribute
    words = []
    for word in attribute.split(" "):
        category = instance_category(word)
        words.append(category_label(category) if category else word)
    return " ".join(words)


def is_counterfactual(r: float | None, threshold: float) -> bool:
    """r_j >= threshold; an unscored attribute (r null) is not flagged."""
    return r is not None and r >= threshold


def flagged_attributes(attributes: Sequence[str], scores: dict[str, float | None],
                       p: TextParams) -> list[tuple[str, bool]]:
    """(readable attribute, counterfactual flag) per attribute, in detect's order."""
    return [(readable_attribute(a, p.readable_relations),
             is_counterfactual(scores.get(a), p.counterfactual_threshold)) for a in attributes]


def node_text(label: str, attributes: Sequence[str], scores: dict[str, float | None],
              p: TextParams) -> str:
    """c_i: the label and the (flagged) attributes joined by ``separator``."""
    parts = [label] if label else []
    for text, flagged in flagged_attributes(attributes, scores, p):
        template = p.counterfactual_attribute if flagged else p.attribute
        parts.append(template.format(attribute=text))
    return p.separator.join(parts)


def hyperedge_text(area_label: str | None, p: TextParams) -> str:
    """z_j: the area label through the ``hyperedge`` template (``missing_area`` when null)."""
    if area_label is None or not area_label.strip():
        return p.missing_area
    return p.hyperedge.format(area=area_label.strip())


def encode_distinct(texts: Sequence[str], encode: Callable[[list[str]], np.ndarray]
                    ) -> np.ndarray:
    """E_θ(texts) as float32 rows, calling ``encode`` once on the distinct texts."""
    distinct = sorted(set(texts))
    vectors = np.asarray(encode(distinct), dtype=np.float32)
    row = {t: k for k, t in enumerate(distinct)}
    return vectors[[row[t] for t in texts]]


class CachedEncoder:
    """E_θ of one list of texts, kept in ``path`` (one .npz: key and table) under a key of the
    model's fingerprint and the texts: a rerun on the same texts (a Table 2 cell retrains TriCL
    on unchanged inputs) reads the table and never loads the model. The key is the whole list,
    not each text: a text's vector depends in its last bits on the batch it was padded in.

    Args:
        path: the cache file (outside DVC's outs: a stage's ``.cache`` folder).
        fingerprint: the model's :func:`model_fingerprint`, called on first use.
        load: returns the real encoder (texts -> float32 rows); called only on a miss.
    """

    def __init__(self, path, fingerprint: Callable[[], str],
                 load: Callable[[], Callable[[list[str]], np.ndarray]]):
        self.path, self.fingerprint, self.load = path, fingerprint, load
        self.hit: bool | None = None  # after a call: whether the table came from the cache

    def key(self, texts: list[str]) -> str:
        import hashlib
        import json

        payload = json.dumps([self.fingerprint(), list(texts)], ensure_ascii=False)
        return hashlib.sha256(payload.encode()).hexdigest()

    def __call__(self, texts: list[str]) -> np.ndarray:
        import gc
        from pathlib import Path

        from gala_core.data.io import atomic_path

        key, path = self.key(texts), Path(self.path)
        if path.is_file():
            try:
                with np.load(path, allow_pickle=False) as stored:
                    if str(stored["key"]) == key:
                        self.hit = True
                        return stored["table"]
            except (OSError, ValueError, KeyError):  # a damaged cache is a miss, then rewritten
                pass
        self.hit = False
        encode = self.load()
        table = np.asarray(encode(list(texts)), dtype=np.float32)
        del encode  # the model goes with it (load() should not keep it), before training
        gc.collect()
        with atomic_path(path) as tmp, tmp.open("wb") as f:
            np.savez(f, key=np.array(key), table=table)
        return table
