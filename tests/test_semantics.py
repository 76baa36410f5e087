"""Step 1 semantics: area labels, counterfactual scores, their ground truth and the LLM path."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gala_core.data import schema
from gala_core.data.bddl import load_problem, parse_problem
from gala_core.data.io import write_table
from gala_core.errors import BddlError, ConfigError
from gala_core.params import compose
from gala_core.scene.areas import (
    AreaTaxonomy,
    EmbeddingAreaLabeller,
    area_accuracy,
    object_accuracy,
)
from gala_core.scene.counterfactual import (
    FEATURES,
    FeatureConfig,
    PredicatePrior,
    attribute_phrase,
    auroc,
    average_precision,
    features,
    ground_truth,
    init_attributes,
    row_target,
)
from gala_core.scene.detect.scene_graph import object_rows
from gala_core.scene.generative import (
    Generator,
    generate_parsed,
    parse_choice,
    parse_score,
)
from tests.support.conf import generation_params, layout_params
from tests.support.paths import REPO_ROOT

AREAS = ["kitchen", "dining room", "living room", "bathroom", "bedroom", "garage"]

# ----------------------------------------------------------------------------- parsers


@pytest.mark.parametrize("text, expected", [
    ("0.8", 0.8), ("Score: .25 because", 0.25), ("80%", 0.8), ("7", 1.0), ("-3", 0.0),
    ("r = 1e-1", 0.1), ("0.3 or 0.9", 0.3), ("1.", 1.0),
])
def test_parse_score_good(text, expected):
    assert parse_score(text) == pytest.approx(expected)


@pytest.mark.parametrize("text", ["", "no idea", "nan", "high", "score: ?", "inf"])
def test_parse_score_bad(text):
    assert parse_score(text) is None


@given(st.floats(min_value=0, max_value=1, allow_nan=False))
def test_parse_score_roundtrip(x):
    assert parse_score(f"The score is {x:.4f}.") == pytest.approx(round(x, 4))


@given(st.text())
@settings(max_examples=300)
def test_parse_score_total(text):
    value = parse_score(text)
    assert value is None or (0.0 <= value <= 1.0 and math.isfinite(value))


@pytest.mark.parametrize("text, expected", [
    ("Kitchen.", "kitchen"), ("I think it is the dining room", "dining room"),
    ("garage, or maybe kitchen", "garage"), ("LIVING_ROOM", "living room"),
    (" bedroom\nbecause of the bed", "bedroom"), ("the roomy kitchenette", None), ("", None),
])
def test_parse_choice(text, expected):
    assert parse_choice(text, AREAS) == expected


def test_parse_choice_free_text():
    assert parse_choice("A sun porch\nwith plants", AREAS, free_text=True) == "sun porch"
    assert parse_choice("Kitchen!", AREAS, free_text=True) == "kitchen"
    assert parse_choice("  \n", AREAS, free_text=True) is None


@given(st.text(), st.booleans())
@settings(max_examples=300)
def test_parse_choice_total(text, free):
    value = parse_choice(text, AREAS, free_text=free)
    assert value is None or value in AREAS or (free and isinstance(value, str) and value)


# ----------------------------------------------------------------------------- metrics


def test_auroc_ap_hand_made():
    y = [True, False, True, False]
    assert auroc(y, [0.9, 0.1, 0.8, 0.3]) == 1.0
    assert auroc(y, [0.1, 0.9, 0.2, 0.8]) == 0.0
    assert auroc(y, [0.5, 0.5, 0.5, 0.5]) == 0.5
    # ranking: pos 0.9, neg 0.8, pos 0.7, neg 0.1 -> precision at positives 1, 2/3
    assert average_precision([True, False, True, False], [0.9, 0.8, 0.7, 0.1]) == \
        pytest.approx((1 + 2 / 3) / 2)
    assert auroc([True, True], [0.1, 0.2]) is None
    assert average_precision([False, False], [0.1, 0.2]) is None


def test_metrics_match_sklearn():
    from sklearn.metrics import average_precision_score, roc_auc_score

    rng = np.random.default_rng(0)
    for _ in range(20):
        y = rng.random(60) < 0.3
        s = np.round(rng.random(60), 1)  # many ties
        if y.all() or not y.any():
            continue
        assert auroc(y, s) == pytest.approx(roc_auc_score(y, s))
        assert average_precision(y, s) == pytest.approx(average_precision_score(y, s))


# ----------------------------------------------------------------------------- ground truth

NORMAL = """(define (problem t_0) (:domain igibson)
 (:objects cookie.n.01_1 cookie.n.01_2 - cookie.n.01 table.n.02_1 - table.n.02
           floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
 (:init (ontop cookie.n.01_1 table.n.02_1) (ontop cookie.n.01_2 table.n.02_1)
        (inroom table.n.02_1 kitchen) (inroom floor.n.01_1 kitchen)
        (onfloor agent.n.01_1 floor.n.01_1))
 (:goal (and (ontop ?cookie.n.01_1 ?table.n.02_1))))"""

COUNTERFACTUAL = """(define (problem t_1) (:domain igibson)
 (:objects cookie.n.01_1 cookie.n.01_2 - cookie.n.01 table.n.02_1 - table.n.02
           basket.n.01_1 - basket.n.01 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
 (:init (ontop cookie.n.01_1 table.n.02_1) (burnt cookie.n.01_1)
        (ontop cookie.n.01_2 table.n.02_1) (onfloor basket.n.01_1 floor.n.01_1)
        (inroom table.n.02_1 dining_room) (inroom floor.n.01_1 kitchen)
        (onfloor agent.n.01_1 floor.n.01_1))
 (:goal (and (ontop ?cookie.n.01_1 ?table.n.02_1))))"""


def test_ground_truth_hand_made():
    truth = ground_truth(parse_problem(COUNTERFACTUAL), parse_problem(NORMAL))
    assert truth["cookie.n.01_1"].positive and not truth["cookie.n.01_1"].added
    assert truth["cookie.n.01_1"].atoms == {"burnt": True, "ontop table.n.02_1": False}
    assert not truth["cookie.n.01_2"].positive
    assert truth["basket.n.01_1"].positive and truth["basket.n.01_1"].added
    # a changed inroom is no twist; agent atoms are not attributes
    assert not truth["table.n.02_1"].positive
    assert "agent.n.01_1" not in init_attributes(parse_problem(NORMAL))
    assert row_target(truth["table.n.02_1"], "inroom dining_room") is False
    assert row_target(truth["basket.n.01_1"], "onfloor floor.n.01_1") is True


def test_ground_truth_examples_of_the_issue(actplan_root):
    defs = actplan_root / "bddl" / "activity_definitions"

    def truth(activity):
        return ground_truth(load_problem(defs / activity / "problem1.bddl"),
                            load_problem(defs / activity / "problem0.bddl"))

    gift = truth("assembling_gift_baskets")
    burnt = [o for o, t in gift.items() if t.atoms.get("burnt")]
    assert len(burnt) == 2 and all(gift[o].positive for o in burnt)
    tea = truth("making_tea")
    assert any(t.positive and t.atoms.get("stained") for o, t in tea.items()
               if o.startswith("teapot"))
    tiles = truth("laying_tile_floors")
    assert any(t.added and t.positive for o, t in tiles.items() if o.startswith("basket"))


def test_init_attributes_match_detect(actplan_root):
    defs = actplan_root / "bddl" / "activity_definitions"
    checked = 0
    for path in sorted(defs.glob("*/problem1.bddl"))[:15]:
        try:
            p = load_problem(path)
        except BddlError:  # malformed upstream files are excluded by prepare too
            continue
        checked += 1
        attrs = init_attributes(p)
        for row in object_rows("s", p, layout_params()):
            assert set(row["attributes"]) == attrs.get(row["object_id"], set()), path
    assert checked >= 10


def test_attribute_phrase_and_prior():
    assert attribute_phrase("not open", "the box") == "the box that is not open"
    assert attribute_phrase("ontop countertop.n.01_1") == "something on top of countertop"
    assert attribute_phrase("onfloor floor.n.01_1") == "something on the floor"
    prior = PredicatePrior().fit(["burnt", "burnt", "ontop a.n.01_1", "ontop b.n.01_1"],
                                 [True, True, False, False])
    p = prior.predict(["burnt", "ontop c.n.01_1", "frozen"])
    assert p[0] > p[2] > p[1]


# ----------------------------------------------------------------------------- embedding backends


@pytest.fixture(scope="module")
def embedder():
    from gala_core.embeddings import shared_embedder

    return shared_embedder()


def test_area_labeller_real_minilm(embedder):
    taxonomy = AreaTaxonomy.from_cfg({a: [a.replace(" ", "_")] for a in AREAS}, "t")
    zero = EmbeddingAreaLabeller(taxonomy, embedder, "things found in a {area}",
                                 zero_shot_weight=1.0)
    out = zero.label([["toilet", "bathtub"], ["bed", "pillow"], ["stove", "countertop"], []])
    assert [a for a, _ in out] == ["bathroom", "bedroom", "kitchen", None]
    assert all(0 < c <= 1 for _, c in out[:3])
    # fitted: a label seen in the fit split follows its observed area
    fitted = EmbeddingAreaLabeller(taxonomy, embedder, "things found in a {area}",
                                   zero_shot_weight=0.0, prior_weight=0.0)
    fitted.fit([("bucket", "garage")] * 3 + [("toilet", "bathroom")])
    assert fitted.label([["bucket"]])[0][0] == "garage"
    acc = area_accuracy(["garage", "kitchen", None], ["garage", "bedroom", None], taxonomy)
    assert acc["accuracy"] == 0.5 and acc["n"] == 2
    # object level: every member with a room counts, under its hyperedge's label
    obj = object_accuracy(["kitchen", "garage"], [["kitchen", "bedroom", None], ["garage"]],
                          taxonomy)
    assert obj == {"accuracy": round(2 / 3, 4), "n": 3}


def test_support_weight_lets_a_room_holder_name_its_hyperedge(embedder):
    """Small objects seen elsewhere outvote the furniture they rest on in a plain mean; with
    the support weight, the member that holds its room itself (own inroom) decides."""
    taxonomy = AreaTaxonomy.from_cfg({a: [a.replace(" ", "_")] for a in AREAS}, "t")
    examples = ([("countertop", "kitchen")] * 4 + [("banana", "dining room")] * 3
                + [("butter", "dining room")] * 3)
    holds = [True] * 4 + [False] * 6
    edge = [["countertop", "banana", "butter"]]

    def labeller(**kw):
        lab = EmbeddingAreaLabeller(taxonomy, embedder, zero_shot_weight=0.0, prior_weight=0.0,
                                    **kw)
        return lab.fit(examples, holds)

    plain = labeller()
    assert plain.label(edge)[0][0] == "dining room"
    assert plain.member_weights(edge[0]).tolist() == [1.0, 1.0, 1.0]
    support = labeller(support_weight=4.0)
    assert support.member_weights(edge[0]).tolist() == [5.0, 1.0, 1.0]
    assert support.label(edge)[0][0] == "kitchen"
    # a peaked p(area | label) weighs more under the informative weight
    peaked = labeller(informative_weight=2.0).member_weights(["countertop"])[0]
    assert abs(peaked - 3.0) < 1e-3
    with pytest.raises(ValueError, match="holds_room has 1 entries for 10 examples"):
        plain.fit(examples, [True])


def test_counterfactual_features_real_minilm(embedder):
    task = ("The task goal is to pack a lunch. There is an apple on the table. "
            "There is also a hammer on the floor. The goal is to put the apple in the bag.")
    cfg = FeatureConfig(("the goal is",), ("also",), ("something broken or burnt",),
                        ("something clean and ordinary",))
    x = features([("apple", "ontop table.n.02_1", task), ("hammer", "onfloor floor.n.01_1", task),
                  ("cookie", "burnt", task)], embedder, cfg)
    f = {name: x[:, k] for k, name in enumerate(FEATURES)}
    assert x.shape == (3, len(FEATURES))
    assert f["goal_mention"].tolist() == [1.0, 0.0, 0.0]
    assert f["desc_mention"].tolist() == [1.0, 1.0, 0.0]
    assert f["additive_cue"].tolist() == [0.0, 1.0, 0.0]
    assert f["is_state"].tolist() == [0.0, 0.0, 1.0]
    assert f["abnormality"][2] > f["abnormality"][0]
    assert f["goal_cos"][0] > f["goal_cos"][1]


# ----------------------------------------------------------------------------- llm backend


def _tiny_model(folder, first_word: str, words: list[str]):
    """A randomly initialised Llama with a word-level tokenizer; its lm_head is zeroed, so
    greedy decoding always emits token 0 (``first_word``): a deterministic 'answer'."""
    import torch
    from tokenizers import Tokenizer
    from tokenizers.models import WordLevel
    from tokenizers.pre_tokenizers import Whitespace
    from transformers import LlamaConfig, LlamaForCausalLM, PreTrainedTokenizerFast

    vocab = {first_word: 0, "[UNK]": 1, "[PAD]": 2, "[EOS]": 3}
    for w in words:
        vocab.setdefault(w, len(vocab))
    tok = Tokenizer(WordLevel(vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = Whitespace()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", pad_token="[PAD]",
                                   eos_token="[EOS]")
    fast.save_pretrained(folder)
    torch.manual_seed(0)
    cfg = LlamaConfig(vocab_size=len(vocab), hidden_size=16, intermediate_size=32,
                      num_hidden_layers=1, num_attention_heads=2, num_key_value_heads=2,
                      max_position_embeddings=1024, pad_token_id=2, eos_token_id=3,
                      bos_token_id=3)
    model = LlamaForCausalLM(cfg)
    with torch.no_grad():
        model.lm_head.weight.zero_()
    model.save_pretrained(folder)
    return str(folder)


def _tiny_vlm(folder, first_word: str):
    """A randomly initialised tiny Llava (CLIP vision tower + Llama) with a local processor;
    its lm_head is zeroed, so greedy decoding always emits ``first_word``."""
    import torch
    from tokenizers import Tokenizer
    from tokenizers.models import WordLevel
    from tokenizers.pre_tokenizers import Whitespace
    from transformers import (
        CLIPImageProcessor,
        CLIPVisionConfig,
        LlamaConfig,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
        PreTrainedTokenizerFast,
    )

    vocab = {first_word: 0, "[UNK]": 1, "[PAD]": 2, "[EOS]": 3, "<image>": 4}
    tok = Tokenizer(WordLevel(vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = Whitespace()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", pad_token="[PAD]",
                                   eos_token="[EOS]", extra_special_tokens={"image_token": "<image>"})
    template = ("{% for m in messages %}USER: {% for c in m['content'] %}{% if c['type'] == "
                "'image' %}<image> {% else %}{{ c['text'] }}{% endif %}{% endfor %}{% endfor %}"
                "{% if add_generation_prompt %} ASSISTANT:{% endif %}")
    LlavaProcessor(image_processor=CLIPImageProcessor(size={"shortest_edge": 8},
                                                      crop_size={"height": 8, "width": 8}),
                   tokenizer=fast, patch_size=4, vision_feature_select_strategy="default",
                   chat_template=template, num_additional_image_tokens=1).save_pretrained(folder)
    cfg = LlavaConfig(
        vision_config=CLIPVisionConfig(hidden_size=8, intermediate_size=16, num_hidden_layers=1,
                                       num_attention_heads=2, image_size=8, patch_size=4,
                                       projection_dim=8),
        text_config=LlamaConfig(vocab_size=len(vocab), hidden_size=16, intermediate_size=32,
                                num_hidden_layers=1, num_attention_heads=2,
                                num_key_value_heads=2, max_position_embeddings=1024,
                                pad_token_id=2, eos_token_id=3, bos_token_id=3),
        image_token_index=4, vision_feature_select_strategy="default", vision_feature_layer=-1)
    torch.manual_seed(0)
    model = LlavaForConditionalGeneration(cfg)
    with torch.no_grad():
        model.lm_head.weight.zero_()
    model.save_pretrained(folder)
    return str(folder)


def _tiny_inputs(tmp_path, frames=()):
    bddl_n = NORMAL
    bddl_c = COUNTERFACTUAL
    base = {"scene": "S", "activity": "a", "frames": list(frames), "gold_1": [], "gold_2": [],
            "gpt4v_plan": [], "gpt4v_correct": None, "gemini_plan": [], "gemini_correct": None,
            "bddl_ok": True, "sources": ["jsonl"], "warnings": [], "problems": [],
            "split_source": "activities.txt"}
    samples = [
        {**base, "sample_id": "S/a/0/sample_0", "split": "train", "variant": "normal",
         "variant_index": 0, "task": "The task goal is to serve cookies. The goal is it.",
         "bddl_path": "p0", "bddl": bddl_n},
        {**base, "sample_id": "S/a/1/sample_0", "split": "train", "variant": "counterfactual",
         "variant_index": 1, "task": "The task goal is to serve cookies. A cookie is burnt.",
         "bddl_path": "p1", "bddl": bddl_c},
    ]
    write_table(samples, tmp_path / "samples.parquet", schema.SAMPLES)
    objs = []
    for s in samples:
        objs += object_rows(s["sample_id"], parse_problem(s["bddl"]), layout_params())
    write_table(objs, tmp_path / "objects.parquet", schema.OBJECTS)
    edges = [{"sample_id": o["sample_id"], "hyperedge_id": f"{o['sample_id']}#e{k}",
              "cluster": -1, "size": 1, "centroid_x": o["x"], "centroid_y": o["y"],
              "member_ids": [o["object_id"]], "member_labels": [o["label"]], "is_noise": True}
             for k, o in enumerate(objs)]
    write_table(edges, tmp_path / "hyperedges.parquet", schema.HYPEREDGES)
    return samples, objs, edges


def _params(tmp_path, **overrides):
    from gala_core.config import select_benchmark

    params = compose(REPO_ROOT / "conf", [f"{k}={v}" for k, v in overrides.items()])
    return select_benchmark(params, "demo")


def test_area_label_llm_end_to_end(tmp_path):
    from gala_core.pipeline.area_label import area_label

    _, _, edges = _tiny_inputs(tmp_path)
    model = _tiny_model(tmp_path / "m_kitchen", "kitchen", ["objects", "area", "home"])
    params = _params(tmp_path, area_label="llm")
    params["area_label"]["model"] = model
    metrics = area_label(params, tmp_path / "samples.parquet", tmp_path / "hyperedges.parquet",
                         tmp_path / "areas.parquet", tmp_path / "m.json", progress=False)
    rows = pq.read_table(tmp_path / "areas.parquet").to_pylist()
    assert len(rows) == len(edges)
    assert {r["area_label"] for r in rows} == {"kitchen"}
    assert all(r["backend"] == "llm" and r["prompt"] and r["raw_output"] for r in rows)
    assert all("cookie" in r["prompt"] or "table" in r["prompt"] or "basket" in r["prompt"]
               for r in rows)
    # each distinct prompt generated once (the two samples share labels)
    assert metrics["generated_prompts"] == len({r["prompt"] for r in rows})
    assert json.loads((tmp_path / "m.json").read_text())["train"]["n"] > 0


def test_counterfactual_llm_end_to_end_unparsable_recorded(tmp_path):
    from gala_core.pipeline.counterfactual_score import counterfactual_score

    _tiny_inputs(tmp_path)
    model = _tiny_model(tmp_path / "m_banana", "banana", ["score", "task"])
    params = _params(tmp_path, counterfactual="llm")
    params["counterfactual"]["model"] = model
    metrics = counterfactual_score(params, tmp_path / "samples.parquet",
                                   tmp_path / "objects.parquet", tmp_path / "s.parquet",
                                   tmp_path / "m.json", progress=False)
    rows = pq.read_table(tmp_path / "s.parquet").to_pylist()
    assert rows and all(r["r"] is None for r in rows)
    assert all("unparsable" in r["problem"] and "max_new_tokens" in r["problem"] for r in rows)
    assert metrics["unscored"] == len(rows)
    distinct = len({(r["sample_id"], r["object_id"], r["attribute"]) for r in rows})
    assert 0 < metrics["generated_prompts"] <= 2 * distinct  # one try + one retry at most


def test_counterfactual_llm_scores(tmp_path):
    from gala_core.pipeline.counterfactual_score import counterfactual_score

    _tiny_inputs(tmp_path)
    model = _tiny_model(tmp_path / "m_one", "1", ["score"])
    params = _params(tmp_path, counterfactual="llm")
    params["counterfactual"]["model"] = model
    counterfactual_score(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
                         tmp_path / "s.parquet", None, progress=False)
    rows = pq.read_table(tmp_path / "s.parquet").to_pylist()
    assert {r["r"] for r in rows} == {1.0} and all(r["problem"] is None for r in rows)


def test_counterfactual_image_text_to_text_with_frames(tmp_path):
    """The paper's VLM path: an image-text-to-text model also sees the instance's frames."""
    from PIL import Image

    from gala_core.pipeline.counterfactual_score import counterfactual_score

    Image.new("RGB", (16, 16), (200, 20, 20)).save(tmp_path / "frame.png")
    _tiny_inputs(tmp_path, frames=["frame.png"])
    params = _params(tmp_path, counterfactual="llm")
    params["counterfactual"].update(model=_tiny_vlm(tmp_path / "vlm", "1"), use_frames=True)
    params["dataset"]["root"] = str(tmp_path)
    metrics = counterfactual_score(params, tmp_path / "samples.parquet",
                                   tmp_path / "objects.parquet", tmp_path / "s.parquet", None,
                                   progress=False)
    rows = pq.read_table(tmp_path / "s.parquet").to_pylist()
    assert rows and {r["r"] for r in rows} == {1.0}
    # the two cookies "on top of table" of one instance share a prompt: generated once
    assert 0 < metrics["generated_prompts"] < len(rows)


class _FakeGenerator:
    """Answers from a table, for the retry logic of generate_parsed."""

    def __init__(self, answers):
        self.answers, self.calls = answers, []

    def generate(self, prompts, images=None, progress=False, desc=""):
        self.calls.append(list(prompts))
        return [self.answers[p] for p in prompts]


def test_generate_parsed_retries_once():
    gen = _FakeGenerator({"a": "0.2", "b": "??", "b!": "0.9", "c": "x", "c!": "y"})
    out = generate_parsed(gen, ["a", "b", "c"], parse_score, "!")
    assert [o.value for o in out] == [0.2, 0.9, None]
    assert gen.calls == [["a", "b", "c"], ["b!", "c!"]]
    assert out[2].problem.startswith("unparsable model output after one retry") and \
        out[2].raw == "y"


def test_generator_caches_distinct_prompts(tmp_path):
    model = _tiny_model(tmp_path / "m", "kitchen", ["a", "b"])
    gen = Generator(generation_params("area_label", model=model, batch_size=2, max_new_tokens=2),
                    "area_label")
    out = gen.generate(["a b", "a", "a b", "a"])
    assert out[0] == out[2] and gen.n_generated == 2
    gen.generate(["a"])
    assert gen.n_generated == 2


# ----------------------------------------------------------------------------- one-line errors


def test_missing_model_path_error(tmp_path):
    with pytest.raises(ConfigError, match="model folder not found.*area_label.model="):
        Generator(generation_params("area_label", model=str(tmp_path / "nope")), "area_label")
    with pytest.raises(ConfigError, match="'counterfactual.model' is empty"):
        Generator(generation_params("counterfactual", model=None), "counterfactual")


def test_model_that_will_not_load_error(tmp_path):
    bad = tmp_path / "broken"
    bad.mkdir()
    (bad / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match="cannot load model .*check that it holds config.json"):
        Generator(generation_params("area_label", model=str(bad)), "area_label")


def test_stage_scripts_fail_with_one_line(tmp_path):
    _tiny_inputs(tmp_path)
    params = _params(tmp_path, area_label="llm", counterfactual="llm")
    params["area_label"]["model"] = str(tmp_path / "missing")
    params["counterfactual"]["model"] = str(tmp_path / "broken")
    (tmp_path / "broken").mkdir()
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    for script, args in [
        ("area_label.py", ["--samples", "samples.parquet", "--hyperedges", "hyperedges.parquet",
                           "--out", "areas.parquet", "--metrics", "a.json"]),
        ("counterfactual_score.py", ["--samples", "samples.parquet", "--objects",
                                     "objects.parquet", "--out", "s.parquet", "--metrics",
                                     "c.json"]),
    ]:
        proc = subprocess.run([sys.executable, str(REPO_ROOT / "stages" / script), *args],
                              cwd=tmp_path, capture_output=True, text=True,
                              env={"PYTHONPATH": str(REPO_ROOT), "HF_HUB_OFFLINE": "1",
                                   "PATH": "/usr/bin:/bin"})
        lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
        assert proc.returncode == 2, proc.stderr
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert ".model" in lines[0]
        assert not (tmp_path / "areas.parquet").exists() and not (tmp_path / "s.parquet").exists()


def test_bad_backend_names_the_switch():
    from gala_core.pipeline.area_label import area_label

    params = compose(REPO_ROOT / "conf")
    params["area_label"]["backend"] = "gpt"
    with pytest.raises(ConfigError, match="area_label=llm"):
        area_label(params, "x", "y", "z")
