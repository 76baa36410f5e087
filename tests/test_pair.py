"""The Corr pair classifier (gala_core/evaluation/pair.py) on a tiny random encoder config
(the MiniLM tokenizer, offline): truncation, frozen layers, determinism, that it learns."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from gala_core.evaluation.pair import (  # noqa: E402
    _batch,
    _logits,
    frozen_states,
    load_pair_model,
    negative_plans,
    oof_pair_probs,
    pair_inputs,
    pair_texts,
    predict_pair,
    subsample,
    top_logits,
    train_pair_model,
)

OBJECTS = ["cup", "plate", "box", "bowl", "book", "shoe", "towel", "apple"]


def _tiny(layers: int = 2, **kw):
    config = transformers.BertConfig(vocab_size=30522, hidden_size=32, num_hidden_layers=layers,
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


def test_frozen_states_then_top_layers_give_the_full_forward():
    model = _tiny(layers=3, freeze_layers=2, seed=1)
    rows = _rows()[:5]  # unequal lengths: the padding must not leak into the states
    model.encoder.eval()
    with torch.no_grad():
        full = _logits(model, _batch(model, rows))
        states = frozen_states(model, rows, batch_size=2)
        split = top_logits(model, states)
    assert [len(h) for h in states] == _batch(model, rows)["attention_mask"].sum(1).tolist()
    assert torch.allclose(full, split, atol=1e-5)
    assert np.allclose(predict_pair(model, rows), predict_pair(model, rows, states=states),
                       atol=1e-6)


def test_oof_probs_come_from_the_model_that_did_not_see_the_row():
    rows = _rows()
    groups = [f"act{i // 4}" for i in range(len(rows))] + ["orphan"]
    rows = rows + [rows[0]]
    train = [i % 3 != 2 for i in range(len(rows))]
    folds = [{"act0", "act2"}, {"act1", "act3"}]
    kw = {"epochs": 2, "lr": 1e-3, "batch_size": 4, "seed": 5}

    def load():
        return _tiny(freeze_layers=1, seed=2)

    probs, logs = oof_pair_probs(load, rows, groups, train, folds, **kw)
    # fold 0 by hand: trained on the training rows outside it (the orphan's too)
    model = load()
    tr = [rows[i] for i, g in enumerate(groups) if g not in folds[0] and train[i]]
    train_pair_model(model, tr, **kw)
    held = [i for i, g in enumerate(groups) if g in folds[0]]
    assert np.allclose(probs[held], predict_pair(model, [rows[i] for i in held]), atol=1e-5)
    assert np.isnan(probs[-1]) and not np.isnan(probs[:-1]).any()  # "orphan" is in no fold
    assert [lg["n_train"] for lg in logs] == [len(tr), sum(
        1 for i, g in enumerate(groups) if g not in folds[1] and train[i])]
    again, _ = oof_pair_probs(load, rows, groups, train, folds, **kw)
    assert np.array_equal(probs[:-1], again[:-1])


def _samples():
    return [{"sample_id": f"s{i}", "activity": f"act{i}", "task": f"task {i}",
             "gold_1": [f"g1_{i}_a", f"g1_{i}_b", f"g1_{i}_c", f"g1_{i}_d"],
             "gold_2": [f"g2_{i}_a", f"g2_{i}_b", f"g2_{i}_c", f"g2_{i}_d"],
             "gpt4v_plan": [f"gpt_{i}"], "gemini_plan": [f"gem_{i}"]} for i in range(3)]


def test_pair_inputs_pair_each_row_with_the_reference_its_judge_row_reads():
    samples = _samples()
    plans = negative_plans(samples, seed=0, kinds=["cut_short"])
    assert set(plans) == {(src, f"s{i}", "cut_short") for src in ("gold_2_vs_1", "gold_1_vs_2")
                          for i in range(3)}
    assert plans[("gold_2_vs_1", "s1", "cut_short")] != samples[1]["gold_2"]
    rows = {"labelled": [{"source": "gpt4v", "sample_id": "s0", "activity": "act0",
                          "label": True},
                         {"source": "gemini", "sample_id": "s1", "activity": "act1",
                          "label": False}],
            "gold": [{"source": "gold_2_vs_1", "sample_id": "s2", "activity": "act2"}],
            "negatives": [{"source": "gold_1_vs_2", "sample_id": "s1", "activity": "act1",
                           "kind": "cut_short"}]}
    out = pair_inputs(samples, rows, plans)
    gpt, gem = out["labelled"]
    assert (gpt["candidate"], gpt["reference"], gpt["label"]) == (["gpt_0"], samples[0]["gold_1"],
                                                                  True)
    assert (gem["candidate"], gem["reference"], gem["label"]) == (["gem_1"], samples[1]["gold_2"],
                                                                  False)
    assert out["gold"][0]["candidate"] == samples[2]["gold_2"]
    assert out["gold"][0]["reference"] == samples[2]["gold_1"] and out["gold"][0]["label"]
    neg = out["negatives"][0]
    assert neg["candidate"] == plans[("gold_1_vs_2", "s1", "cut_short")]
    assert neg["reference"] == samples[1]["gold_2"] and not neg["label"]
    assert neg["task"] == "task 1" and neg["activity"] == "act1"
    rows["negatives"][0]["kind"] = "no_placing"
    with pytest.raises(KeyError, match="was not remade"):
        pair_inputs(samples, rows, plans)


def test_subsample_is_seeded_sorted_and_bounded():
    a = subsample(100, 10, seed=3)
    assert a == subsample(100, 10, seed=3) and a == sorted(a) and len(set(a)) == 10
    assert a != subsample(100, 10, seed=4)
    assert subsample(5, 10, seed=0) == [0, 1, 2, 3, 4]
