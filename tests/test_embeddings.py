"""The text embedder's on-disk store: a second process reads the very vectors a miss computes
and never loads MiniLM; a broken store costs time, never a run."""

from __future__ import annotations

import numpy as np
import pytest

from gala_core import embeddings
from gala_core.embeddings import TextEmbedder

TEXTS = ["put the cup on the table", "open the fridge", "wipe the counter with the rag"]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(embeddings.CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_a_second_embedder_reads_the_store_without_loading_the_model(cache):
    first = TextEmbedder()
    vectors = first.encode(TEXTS)
    assert first.computed == 3 and first._model is not None
    assert vectors.dtype == np.float32 and np.allclose(np.linalg.norm(vectors, axis=1), 1.0)
    [store] = list((cache / "text-embeddings").glob("*.sqlite"))
    assert store.stat().st_size > 0

    second = TextEmbedder()  # as the next stage or a Table 2 cell would
    again = second.encode(list(reversed(TEXTS)))
    assert second.computed == 0 and second._model is None and second.store.hits == 3
    assert again[::-1].tobytes() == vectors.tobytes()
    # a new text is computed (the model loads now) and joins the store
    mixed = second.encode([TEXTS[0], "close the door"])
    assert second.computed == 1 and second._model is not None
    assert mixed[0].tobytes() == vectors[0].tobytes()
    assert TextEmbedder().store.get(["close the door"])["close the door"].tobytes() == \
        mixed[1].tobytes()


def test_a_stored_vector_is_the_one_any_batch_computes(cache, monkeypatch):
    """The store keys single texts: a text's vector must not depend on its batch (float64
    forward pass, rounded to float32)."""
    monkeypatch.setenv(embeddings.CACHE_ENV, "off")
    batched = TextEmbedder(batch_size=128).encode(TEXTS + ["a much longer text " * 8])
    alone = np.stack([TextEmbedder().encode([t])[0] for t in TEXTS])
    assert alone.tobytes() == batched[:3].tobytes()


def test_cache_off_and_a_damaged_store_compute_every_text(cache, monkeypatch):
    reference = TextEmbedder(store=False).encode(TEXTS)
    monkeypatch.setenv(embeddings.CACHE_ENV, "off")
    assert TextEmbedder().store is None
    monkeypatch.setenv(embeddings.CACHE_ENV, str(cache))
    path = TextEmbedder().store.path
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a database" * 100)
    damaged = TextEmbedder()
    out = damaged.encode(TEXTS)
    assert damaged.store.broken and damaged.computed == 3
    assert out.tobytes() == reference.tobytes()


def test_the_key_follows_the_model_files(tmp_path, cache):
    """Another model folder (other bytes) gets another store: vectors never cross models."""
    import shutil

    other = tmp_path / "model"
    shutil.copytree(embeddings.default_model_dir(), other)
    (other / "config_sentence_transformers.json").write_text(
        (other / "config_sentence_transformers.json").read_text() + "\n")
    assert TextEmbedder(str(other)).store.path != TextEmbedder().store.path
