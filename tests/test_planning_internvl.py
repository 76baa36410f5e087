"""CPU proofs of the internvl backend on a tiny randomly initialised InternVL config.

The pattern of transformers' own InternVL tests: a config small enough for a CPU, random
weights, and here a word-level tokenizer built from the records' text (nothing downloaded).
"""

from __future__ import annotations

import pytest
import torch
from PIL import Image

from gala_core.errors import GalaError
from gala_core.planning import internvl as ivl
from gala_core.planning.train import train
from tests.support.conf import internvl_options, train_args


def _records(root):
    Image.new("RGB", (80, 60), (180, 40, 40)).save(root / "frame0.png")
    (root / "broken.png").write_bytes(b"not a png")
    base = {"frames": [], "target": "walk_to(table)\ngrab(cookie)\nplace_inside(basket, cookie)"}
    return [
        {**base, "sample_id": "a", "frames": ["frame0.png"],
         "prompt": "<image>\nPut the cookie in the basket.\n<hypergraph/>"},
        {**base, "sample_id": "b", "frames": ["frame0.png", "broken.png", "gone.png"],
         "prompt": "<image>\n<image>\n<image>\nPut the cookie in the basket."},
        {**base, "sample_id": "c", "prompt": "Put the cookie in the basket (text only)."},
    ]


@pytest.fixture()
def tiny_internvl(tmp_path):
    from transformers import InternVLForConditionalGeneration

    records = _records(tmp_path)
    tok = ivl.build_word_tokenizer([r["prompt"] + " " + r["target"] for r in records])
    cfg, size = ivl.random_config(len(tok), tok.convert_tokens_to_ids("<IMG_CONTEXT>"))
    torch.manual_seed(0)
    model = InternVLForConditionalGeneration(cfg)
    opts = internvl_options(image_size=size, max_length=512, gradient_checkpointing=False)
    return ivl.InternVLPlanner(model, tok, opts, image_root=tmp_path), records, tmp_path


def test_one_training_step_and_one_generation(tiny_internvl):
    planner, records, tmp = tiny_internvl
    items = [planner.encode(r) for r in records]
    assert [it["pixel_values"].shape[0] if it["pixel_values"] is not None else 0
            for it in items] == [1, 1, 0]
    # the answer alone is supervised: labels are -100 on every prompt token
    first = items[0]
    assert first["labels"][:len(first["input_ids"])] == [-100] * len(first["input_ids"])
    assert first["labels"][len(first["input_ids"]):] == first["answer"]
    n_context = first["input_ids"].count(planner.model.config.image_token_id)
    assert n_context == planner.image_seq_length
    before = {k: v.clone() for k, v in planner.model.state_dict().items()}
    args = train_args(epochs=1, lr=1e-3, global_batch_size=3, per_device_batch_size=3,
                     max_steps=1, resume="never")
    result = train(planner.model, items, planner.collate, planner.loss, args,
                   checkpoint_dir=tmp / "ck", live_dir=None, hash_extra={}, progress=False)
    assert result["steps"] == 1 and torch.isfinite(torch.tensor(result["losses"][0]))
    changed = [k for k, v in planner.model.state_dict().items()
               if not torch.equal(v, before[k])]
    assert any("vision_tower" in k for k in changed) and any("language_model" in k
                                                             for k in changed)
    texts = planner.generate(records[:2], max_new_tokens=6)
    assert len(texts) == 2 and all(isinstance(t[0], str) for t in texts)
    sampled = planner.generate(records[:1], max_new_tokens=4, do_sample=True,
                               num_return_sequences=2)
    assert len(sampled[0]) == 2


def test_frames_that_fail_to_load_are_dropped_with_the_reason(tiny_internvl):
    planner, records, _ = tiny_internvl
    item = planner.encode(records[1])
    assert len(item["problems"]) == 2
    assert "broken.png" in item["problems"][0] and "gone.png" in item["problems"][1]
    assert all(p.startswith("frame failed to load") for p in item["problems"])
    # one image block for the one frame that loaded, none for the two that failed
    assert item["input_ids"].count(planner.model.config.image_token_id) == \
        planner.image_seq_length


def test_over_max_length_keeps_the_answer_and_says_so(tiny_internvl):
    planner, records, _ = tiny_internvl
    full = planner.encode(records[2])
    planner.opts.max_length = len(full["input_ids"]) + len(full["answer"]) - 3
    item = planner.encode(records[2])
    assert item["truncated"] and any("max_length" in p for p in item["problems"])
    assert len(item["input_ids"]) + len(item["answer"]) == planner.opts.max_length
    assert item["answer"] == full["answer"]
    assert item["labels"][-len(item["answer"]):] == item["answer"]


def test_lora_wraps_the_language_model_only(tiny_internvl):
    planner, _, _ = tiny_internvl
    opts = internvl_options(method="lora", lora_r=2, lora_alpha=4, gradient_checkpointing=False,
                               lora_target_modules=["q_proj", "v_proj"])
    model = ivl.prepare_for_training(planner.model, opts)
    trainable = [n for n, p in model.named_parameters() if p.requires_grad]
    assert trainable and all("lora_" in n and "language_model" in n for n in trainable)


def test_missing_model_path_is_a_clear_error(tmp_path):
    with pytest.raises(GalaError, match="InternVL model folder not found.*model_path"):
        ivl.load_model(tmp_path / "InternVL3-8B-hf")
    with pytest.raises(GalaError, match="gala.json missing"):
        ivl.load_finetuned(tmp_path)


def test_training_flops_count_a_frozen_vision_tower_forward_only():
    # 6 N T for the language model; 2 (frozen) or 6 (trained) N_v T_v for the vision tower
    assert ivl.training_flops(10, 5, tokens=3, patches=4, freeze_vision=True) == 6 * 30 + 2 * 20
    assert ivl.training_flops(10, 5, tokens=3, patches=4, freeze_vision=False) == 6 * 30 + 6 * 20


def test_throughput_from_the_encoded_items(tiny_internvl):
    planner, _, _ = tiny_internvl
    model = planner.model
    n_vision = sum(p.numel() for n, p in model.named_parameters() if "vision_tower" in n)
    n_lm = sum(p.numel() for p in model.parameters()) - n_vision
    assert n_vision > 0 and n_lm > 0
    image = torch.zeros(2, 3, 56, 56)  # two frames of one sequence
    items = [{"input_ids": [1] * 10, "answer": [2] * 5, "pixel_values": image},
             {"input_ids": [1] * 20, "answer": [2] * 5, "pixel_values": None}]
    out = ivl.throughput(model, items, steps=2, global_batch=4, seconds=2.0,
                         freeze_vision=True, image_size=56, world=2, peak_tflops=1e-4)
    # 8 sequences of (15 + 25) / 2 = 20 tokens in 2 s; 1 frame per sequence of (56/14)^2 patches
    assert out["tokens_per_s"] == 80
    flops = 6 * n_lm * 160 + 2 * n_vision * 8 * 1 * 16
    assert out["mfu_pct"] == round(100 * flops / 2.0 / (1e-4 * 1e12 * 2), 1) > 1.0
    assert ivl.throughput(model, [], 2, 4, 2.0, True, 56)["tokens_per_s"] is None
