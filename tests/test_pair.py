"""The Corr pair classifier (gala_core/evaluation/pair.py) on a tiny random encoder config
(the MiniLM tokenizer, offline): truncation, frozen layers, determinism, that it learns."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from gala_core.evaluation.pair import (  # noqa: E402
    _batch,
    load_pair_model,
    pair_texts,
    predict_pair,
    train_pair_model,
)

OBJECTS = ["cup", "plate", "box", "bowl", "book", "shoe", "towel", "apple"]


def _tiny(**kw):
    config = transformers.BertConfig(vocab_size=30522, hidden_size=32, num_hidden_layers=2,
                                     num_attention_heads=2, intermediate_size=64,
                                     max_position_embeddings=128)
    return load_pair_model(config=config, **kw)


def _rows():
    rows = []
    for i, obj in enumerate(OBJECTS):
        ref = [f"walk_to({obj}_1)", f"grab({obj}_1)", f"place_inside(box_1, {obj}_1)"]
        other = OBJECTS[(i + 3) % len(OBJECTS)]
        rows.append({"task": f"put the {obj} away", "reference": ref, "candidate": ref,
                     "label": True})
        rows.append({"task": f"put the {obj} away", "reference": ref,
                     "candidate": [f"switch_on({other}_1)", "repeat(", ")"], "label": False})
    return rows


def test_pair_texts_put_task_and_reference_first():
    a, b = pair_texts("tidy up", ["grab(cup)", "open(box)"], ["grab(cup)"])
    assert a == "tidy up [SEP] grab(cup); open(box)" and b == "grab(cup)"


def test_inputs_are_truncated_to_max_tokens():
    model = _tiny(max_tokens=24)
    long = {"task": "x " * 200, "reference": ["grab(cup)"] * 50, "candidate": ["grab(cup)"] * 50,
            "label": True}
    enc = _batch(model, [long])
    assert enc["input_ids"].shape[1] == 24


def test_frozen_layers_do_not_train():
    model = _tiny(freeze_layers=1)
    frozen = [p.detach().clone() for p in model.encoder.encoder.layer[0].parameters()]
    top = [p.detach().clone() for p in model.encoder.encoder.layer[1].parameters()]
    train_pair_model(model, _rows(), epochs=1, lr=1e-3, batch_size=8)
    assert all(torch.equal(a, b) for a, b in zip(frozen, model.encoder.encoder.layer[0]
                                                  .parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(top, model.encoder.encoder.layer[1]
                                                      .parameters()))


def test_training_is_deterministic_and_learns_the_toy_task():
    rows = _rows()
    runs = []
    for _ in range(2):
        model = _tiny(seed=3)
        log = train_pair_model(model, rows, epochs=15, lr=2e-3, batch_size=8, seed=3)
        runs.append((log, predict_pair(model, rows)))
    (log, p), (log2, p2) = runs
    assert log["epoch_loss"] == log2["epoch_loss"] and np.array_equal(p, p2)
    assert log["epoch_loss"][-1] < 0.5 * log["epoch_loss"][0]
    y = np.array([r["label"] for r in rows])
    assert p[y].min() > p[~y].max()  # separates its (trivial) training pairs
    assert log["steps"] == 15 * 2 and log["cpu_s_per_step"] > 0.0
