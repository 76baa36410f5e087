"""finetune's byte-identical speed-ups: the feature cache, the thread setting, bucketing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

from gala_core.data import schema
from gala_core.data.io import write_table
from gala_core.params import conf_section
from gala_core.planning import feature_cache, tiny
from tests.support.conf import tiny_config
from tests.test_planning import records


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv(feature_cache.CACHE_ENV, str(d))
    return d


@pytest.fixture
def threads_restored():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _examples_equal(a: list, b: list) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert x.sample_id == y.sample_id and x.target == y.target and x.routes == y.routes
        assert x.mentions == y.mentions and x.problems == y.problems
        for name in ("task", "mention_feats", "mention_index", "mention_kind", "mention_support",
                     "mention_rank", "target_states", "pointer_codes", "mention_texts"):
            u, v = getattr(x, name), getattr(y, name)
            assert u.dtype == v.dtype or name.startswith("mention_"), name
            assert u.shape == v.shape and np.array_equal(u, v), name


def test_cached_features_are_the_computed_ones_and_skip_the_text_model(tmp_path, cache_dir):
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    rs = records(5)
    path = tmp_path / "train.parquet"
    write_table(rs, path, schema.SFT_RECORDS)
    loads = []

    def make_encoder():
        loads.append(1)
        return tiny.HashedText()

    fresh, hit = feature_cache.cached_featurise(path, rs, cfg, make_encoder)
    assert not hit and loads == [1]
    again, hit = feature_cache.cached_featurise(path, rs, cfg, make_encoder)
    assert hit and loads == [1]  # read back: the text model is never built
    _examples_equal(fresh, again)
    _examples_equal(fresh, tiny.featurise(rs, cfg, tiny.HashedText()))
    # the architecture is not an input of the features: one entry serves a schedule search
    assert feature_cache.cached_featurise(path, rs, replace(cfg, dropout=0.3, ffn_mult=2,
                                                            d_model=48), make_encoder)[1]
    assert sum(len(e.target) for e in again) > 0 and again[0].pointer_codes.ndim == 2

    # another file, another setting or another subset of records is another entry
    write_table(rs[:4], path, schema.SFT_RECORDS)
    assert not feature_cache.cached_featurise(path, rs[:4], cfg, make_encoder)[1]
    assert not feature_cache.cached_featurise(path, rs[:4], tiny_config(
        d_model=32, heads=2, dropout=0.0, text_encoder="hashed", max_mentions=3),
        make_encoder)[1]
    assert not feature_cache.cached_featurise(path, rs[:3], cfg, make_encoder)[1]
    assert len(loads) == 4
    assert len(list((cache_dir / "tiny-features").glob("*.npz"))) == 4


def test_a_torn_cache_entry_is_recomputed(tmp_path, cache_dir):
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    rs = records(3)
    path = tmp_path / "train.parquet"
    write_table(rs, path, schema.SFT_RECORDS)
    fresh, _ = feature_cache.cached_featurise(path, rs, cfg, tiny.HashedText)
    (entry,) = (cache_dir / "tiny-features").glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:100])
    again, hit = feature_cache.cached_featurise(path, rs, cfg, tiny.HashedText)
    assert not hit
    _examples_equal(fresh, again)


def test_cache_off(tmp_path, monkeypatch):
    monkeypatch.setenv(feature_cache.CACHE_ENV, "off")
    assert feature_cache.cache_root() is None
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    rs = records(2)
    path = tmp_path / "train.parquet"
    write_table(rs, path, schema.SFT_RECORDS)
    assert not feature_cache.cached_featurise(path, rs, cfg, tiny.HashedText)[1]
    assert not feature_cache.cached_featurise(path, rs, cfg, tiny.HashedText)[1]


def test_the_text_model_keeps_its_thread_count_to_its_own_calls(threads_restored):
    """Loading and calling MiniLM used to set torch to 1 thread for the whole process, so
    training ran on 1 whatever finetune.num_threads said."""
    torch.set_num_threads(3)
    encoder = tiny.text_encoder("minilm")
    inside: list[int] = []
    model = encoder.embedder.model
    real_encode = model.encode

    def spy(*args, **kwargs):
        inside.append(torch.get_num_threads())
        return real_encode(*args, **kwargs)

    model.encode = spy
    bert = encoder.bert[1]  # the token states' BERT (load_bert), not the embedder's
    in_bert: list[int] = []
    hook = bert.register_forward_pre_hook(lambda *_: in_bert.append(torch.get_num_threads()))
    try:
        vecs = encoder.encode(["a red apple on the counter"])
        states = encoder.token_states(["put the apple in the fridge"], 16)
    finally:
        model.encode = real_encode
        hook.remove()
    assert inside == [1]  # the embedder's own calls: 1 thread (embeddings.py says why)
    assert in_bert[-1] == 3  # the planner's token states: the process's (finetune's) threads
    assert torch.get_num_threads() == 3  # the process's setting is what it was
    assert vecs.shape == (1, 384) and abs(float(np.linalg.norm(vecs[0])) - 1.0) < 1e-5
    assert states[0].shape[1] == 384 and states[0].shape[0] >= 6


@pytest.mark.parametrize("threads", [1, 3])
def test_finetune_trains_on_finetune_num_threads_after_loading_the_text_model(
        tmp_path, cache_dir, threads, threads_restored):
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.sft_build import sft_build
    from tests.test_planning import _sft_inputs

    params = _sft_inputs(tmp_path)
    sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
              tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)
    params["finetune"] = conf_section("finetune")
    params["finetune"].update(num_threads=threads, max_steps=2, epochs=2)
    params["finetune"]["tiny"].update(d_model=32, heads=2, text_encoder="minilm")
    torch.set_num_threads(2)
    stats = finetune(params, tmp_path / "sft", tmp_path / "ft", progress=False)
    assert stats["train_threads"] == [threads]
    assert stats["steps"] == 2


def test_finetune_model_is_byte_identical_from_the_feature_cache(tmp_path, cache_dir):
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.sft_build import sft_build
    from tests.test_planning import _sft_inputs

    params = _sft_inputs(tmp_path)
    sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
              tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)
    params["finetune"] = conf_section("finetune")
    params["finetune"].update(max_steps=3, epochs=2, resume="never", num_threads=1)
    params["finetune"]["tiny"].update(d_model=32, heads=2, text_encoder="hashed")
    finetune(params, tmp_path / "sft", tmp_path / "a", progress=False)
    assert len(list((cache_dir / "tiny-features").glob("*.npz"))) == 1
    finetune(params, tmp_path / "sft", tmp_path / "b", progress=False)
    a = (tmp_path / "a" / "model" / "model.safetensors").read_bytes()
    assert a == (tmp_path / "b" / "model" / "model.safetensors").read_bytes()
    assert (tmp_path / "a" / "model" / "config.json").read_text() == \
        (tmp_path / "b" / "model" / "config.json").read_text()


def test_two_thread_training_gives_the_same_model_bytes_twice(tmp_path, cache_dir,
                                                             threads_restored):
    """ALFRED trains on 2 threads (conf/benchmark/alfred.yaml): the setting must stay
    deterministic run to run, with dropout on (its masks come from the seeded generator)."""
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.sft_build import sft_build
    from tests.test_planning import _sft_inputs

    params = _sft_inputs(tmp_path)
    sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
              tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)
    params["finetune"] = conf_section("finetune")
    params["finetune"].update(max_steps=4, epochs=4, resume="never", num_threads=2)
    params["finetune"]["tiny"].update(d_model=64, heads=2, text_encoder="hashed", dropout=0.1)
    runs = []
    for name in ("a", "b"):
        stats = finetune(params, tmp_path / "sft", tmp_path / name, progress=False)
        assert stats["train_threads"] == [2] and stats["steps"] == 4
        runs.append((tmp_path / name / "model" / "model.safetensors").read_bytes())
    assert runs[0] == runs[1]


def test_bucketing_by_encoder_length_pads_the_encoder_less(tmp_path):
    from gala_core.pipeline.finetune import _bucket_lengths
    from gala_core.planning.train import epoch_batches

    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    rs = [dict(r, task="word " * (1 + 7 * (i % 5)), target_plan=r["target_plan"][:1 + i % 4])
          for i, r in enumerate(records(64))]
    ex = tiny.featurise(rs, cfg, tiny.HashedText())

    def padding(bucket: str) -> tuple[int, int]:
        """Padded slots of the epoch's batches: (encoder, plan)."""
        lengths, slabs = _bucket_lengths({"bucket": bucket}, ex)
        batches = epoch_batches(len(ex), 4, 0, 0, lengths, slabs)
        assert sorted(j for b in batches for j in b) == list(range(len(ex)))  # each once
        pad = [0, 0]
        for batch in batches:
            for k, size in enumerate((lambda j: len(ex[j].task) + len(ex[j].mentions),
                                      lambda j: len(ex[j].target))):
                t = [size(j) for j in batch]
                pad[k] += max(t) * len(t) - sum(t)
        return pad[0], pad[1]

    target, encoder, grid = padding("target"), padding("encoder"), padding("grid")
    assert encoder[0] < target[0] and target[1] < encoder[1]
    # grid: close in both lengths, less plan padding than encoder's for some encoder padding
    assert grid[1] < encoder[1] and grid[0] < target[0]
    with pytest.raises(Exception, match="finetune.bucket must be one of"):
        _bucket_lengths({"bucket": "width"}, ex)


def test_predict_reads_its_features_from_the_cache_and_writes_the_same_plans(
        tmp_path, cache_dir, monkeypatch):
    """predict featurises each split file through the feature cache: a rerun on the same SFT
    file never builds the text encoder and writes the same bytes as a run without the cache."""
    from gala_core.params import benchmark_params
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.predict import predict
    from gala_core.pipeline.sft_build import sft_build
    from tests.test_planning import _sft_inputs

    inputs = _sft_inputs(tmp_path)
    params = benchmark_params("actplan1k")
    params["dataset"]["root"] = inputs["dataset"]["root"]
    params["sft"] = inputs["sft"]
    sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
              tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)
    params["finetune"].update(max_steps=2, epochs=1, resume="never", num_threads=1)
    params["finetune"]["tiny"].update(d_model=32, heads=2, text_encoder="hashed")
    params["planner"].update(num_candidates=2, max_new_tokens=12)
    finetune(params, tmp_path / "sft", tmp_path / "ft", progress=False)
    built = []
    real = tiny.text_encoder
    monkeypatch.setattr(tiny, "text_encoder", lambda name: built.append(name) or real(name))

    def run(out):
        predict(params, tmp_path / "sft", tmp_path / "objects.parquet", tmp_path / "ft" / "model",
                tmp_path / out, progress=False)
        return (tmp_path / out / "val.parquet").read_bytes()

    first = run("a")
    assert built == ["hashed"]  # a miss: featurised with the text encoder
    assert run("b") == first and built == ["hashed"]  # a hit: no encoder built
    monkeypatch.setenv(feature_cache.CACHE_ENV, "off")
    assert run("c") == first and built == ["hashed", "hashed"]


def test_task_token_states_are_those_of_batches_in_record_order():
    """token_states encodes each distinct text once, in batches sorted by length (a short last
    batch padded by a filler text): every text's states are what batches of 32 in record order
    gave (the code before), repeated texts included."""
    encoder = tiny.text_encoder("minilm")
    words = "put the washed apple and two mugs from the cabinet into the fridge".split()
    texts = [" ".join(words[:1 + (7 * i) % len(words)]) for i in range(45)]
    texts += texts[:20] + ["", "fridge"]  # repeats, an empty and a one-word text
    st = encoder.embedder.model
    tok, bert = st.tokenizer, st[0].auto_model
    reference = []
    with torch.no_grad(), encoder.embedder.threads():
        for i in range(0, len(texts), 32):
            batch = tok(texts[i:i + 32], padding=True, truncation=True, max_length=24,
                        return_tensors="pt")
            hidden = bert(**batch).last_hidden_state
            reference += [h[m.bool()].numpy().astype(np.float32)
                          for h, m in zip(hidden, batch["attention_mask"])]
    states = encoder.token_states(texts, 24)
    assert len(states) == len(texts) == 67
    assert len({len(s) for s in states}) >= 8  # texts of many lengths: batches were regrouped
    # the float64 pass rounded to float32 may move a value by one ulp when its batch's
    # padding differs (measured: a few values in ten million), never by more
    same = total = 0
    for got, want in zip(states, reference):
        assert got.dtype == np.float32 and got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        same, total = same + int((got == want).sum()), total + want.size
    assert same >= total - 3, (same, total)
    alone = encoder.token_states(["fridge"], 24)  # one short text: the filler pads it
    np.testing.assert_allclose(alone[0], reference[-1], rtol=0, atol=1e-9)


def test_task_token_states_are_the_same_bytes_on_1_and_2_threads(threads_restored):
    """token_states runs on finetune.num_threads (ALFRED: 2), so its arrays, and every
    featurised example and model after them, must not depend on the thread count."""
    encoder = tiny.text_encoder("minilm")
    words = ("pick up the rinsed knife from the counter slice the bread put a slice in the "
             "microwave then carry the mug to the coffee machine and turn it on").split()
    texts = [" ".join(words[(3 * i) % 7:(3 * i) % 7 + 1 + (5 * i) % 24]) for i in range(150)]
    by_threads = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        by_threads[threads] = encoder.token_states(texts, 48)
    assert len({len(s) for s in by_threads[1]}) >= 15  # many lengths: several batches
    for one, two in zip(by_threads[1], by_threads[2], strict=True):
        assert one.shape == two.shape and one.tobytes() == two.tobytes()


def test_a_checkpoint_of_another_bucketing_or_thread_count_is_not_resumed(
        tmp_path, cache_dir, threads_restored):
    """Both decide the model's bytes, so a rerun after changing one starts afresh instead of
    continuing the other run's checkpoints (which persist between DVC runs)."""
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.sft_build import sft_build
    from tests.test_planning import _sft_inputs

    params = _sft_inputs(tmp_path)
    sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
              tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)
    params["finetune"] = conf_section("finetune")
    params["finetune"].update(epochs=4, global_batch_size=2, per_device_batch_size=2,
                              save_every_steps=2, resume="auto", num_threads=1,
                              bucket="target")
    params["finetune"]["tiny"].update(d_model=32, heads=2, text_encoder="hashed")
    out = tmp_path / "ft"
    first = finetune(params, tmp_path / "sft", out, progress=False)
    assert first["steps"] > 2 and any((out / "checkpoints").glob("step_*"))
    assert finetune(params, tmp_path / "sft", out, progress=False)["resumed_from"]
    for change in ({"bucket": "grid"}, {"num_threads": 2}):
        params["finetune"].update(change)
        assert finetune(params, tmp_path / "sft", out, progress=False)["resumed_from"] is None


def test_the_feature_key_names_the_code_the_process_loaded(tmp_path):
    """An entry is keyed by the featurising code as this process first read it, so a file
    edited during a long run does not key the old code's features as the new code's; a new
    process (here: the memo cleared) keys the edited file apart."""
    code, sft = tmp_path / "featurise.py", tmp_path / "train.parquet"
    code.write_text("VERSION = 1\n")
    sft.write_bytes(b"records")
    cfg = tiny_config(text_encoder="hashed")
    first = feature_cache.feature_key(sft, cfg, True, [code])
    code.write_text("VERSION = 2\n")
    assert feature_cache.feature_key(sft, cfg, True, [code]) == first
    feature_cache.source_bytes.cache_clear()
    assert feature_cache.feature_key(sft, cfg, True, [code]) != first


# ---------------------------------------------------------- featurise's vectorised forms


def test_holds_is_the_one_hot_sum_it_replaced():
    """_pointer_code's holds_pending: the supports of the pending mentions scattered into a
    mask, against the (B, M, M) one-hot summed over the pending mentions it replaced."""
    gen = torch.Generator().manual_seed(0)
    for b, m in ((1, 1), (3, 5), (8, 17), (64, 40)):
        support = torch.randint(-1, m, (b, m), generator=gen)
        pending = (torch.rand(b, m, generator=gen) < 0.4) & (support >= 0)
        want = (nn.functional.one_hot(support.clamp(min=0), m)
                * pending.unsqueeze(-1)).sum(1) > 0
        got = tiny._holds(support, pending, m)
        assert got.dtype == torch.bool and torch.equal(got, want)
    # the support (column) is marked, not the pending mention (row) itself
    support = torch.tensor([[-1, 0, 0, 1]])
    pending = torch.tensor([[False, True, False, True]])
    assert tiny._holds(support, pending, 4).tolist() == [[True, True, False, False]]


def test_pointer_codes_of_featurise_match_the_one_hot_form(monkeypatch):
    """The teacher-forcing codes featurise stores, with _holds swapped for the one-hot sum."""
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    rs = records(6)
    fast = tiny.featurise(rs, cfg, tiny.HashedText())
    monkeypatch.setattr(tiny, "_holds", lambda support, pending, n: (
        nn.functional.one_hot(support.clamp(min=0), n) * pending.unsqueeze(-1)).sum(1) > 0)
    slow = tiny.featurise(rs, cfg, tiny.HashedText())
    assert any((e.pointer_codes >= 8).any() for e in slow)  # some mention holds a pending one
    for x, y in zip(fast, slow, strict=True):
        assert x.pointer_codes.tobytes() == y.pointer_codes.tobytes()


def _mentions_for_tests() -> list:
    rng = np.random.default_rng(0)
    words = ["cookie", "basket", "table", "kitchen", "shelf"]
    out = []
    for i in range(23):
        flags = [float(x) for x in rng.integers(0, 2, tiny.N_FLAGS)] if i % 3 else []
        out.append(tiny.Mention(
            f"{words[i % 5]}_{i}", words[i % 5], i % 4, i % 3,
            knowledge="" if i % 4 == 0 else f"on top of {words[(i + 1) % 5]}",
            area="" if i % 5 == 1 else words[(i + 2) % 5],
            counterfactual=float(rng.random()) / 3.0,  # not a float32: the cast is tested
            object_ids=[f"o{i}", f"o{i + 1}"][:1 + i % 2], flags=flags,
            support=words[(i + 3) % 5] if i % 2 else ""))
    return out


def test_mention_features_are_the_per_mention_concatenation():
    """featurise's (M, 3 * dim + 2 + N_FLAGS) text and scalar columns against the per-mention
    np.concatenate they replaced, bytes and dtype."""
    dim = 8
    ms = _mentions_for_tests()
    texts = sorted({t for m in ms for t in (m.words, m.knowledge, m.area) if t})
    rng = np.random.default_rng(1)
    vec_of = {t: rng.standard_normal(dim).astype(np.float32) for t in texts}
    text_id = {t: k for k, t in enumerate(texts)}
    zero = np.zeros(dim, np.float32)
    want = np.stack([np.concatenate([
        vec_of.get(m.words, zero), vec_of.get(m.knowledge, zero) if m.knowledge else zero,
        vec_of.get(m.area, zero) if m.area else zero,
        np.array([m.counterfactual, float(bool(m.knowledge))], np.float32),
        np.array(m.flags or [0.0] * tiny.N_FLAGS, np.float32)]) for m in ms])
    table = np.concatenate([zero[None], *(vec_of[t][None] for t in texts)])
    ids = np.array([[text_id[t] if t else -1 for t in (m.words, m.knowledge, m.area)]
                    for m in ms], np.int64)
    cfg = tiny_config(text_dim=dim)
    got = np.concatenate([tiny._mention_text_features(table, ids),
                          tiny._mention_scalars(ms, cfg)], axis=1)
    assert got.dtype == want.dtype == np.float32 and got.shape == want.shape
    assert got.tobytes() == want.tobytes()
    assert (ids == -1).any() and any(not m.flags for m in ms)  # both zero paths were taken


def test_the_cache_header_writes_each_mention_as_asdict_does():
    """feature_cache's header: a mention's dict as dataclasses.asdict gives it, the same JSON
    bytes (keys, order, values); a field of another type falls back to asdict."""
    import json
    from dataclasses import asdict

    as_dict = feature_cache._mention_dict()
    ms = _mentions_for_tests()
    assert json.dumps([as_dict(m) for m in ms]) == json.dumps([asdict(m) for m in ms])
    odd = replace(ms[1], flags=(1.0, 0.0), object_ids=[["nested"]])
    assert json.dumps(as_dict(odd)) == json.dumps(asdict(odd))
    assert as_dict(odd)["object_ids"] is not odd.object_ids  # asdict's copy


def test_load_bert_is_sentence_transformers_module_0():
    """MiniLMText's token states come from load_bert, without sentence-transformers: the same
    weights, buffers, config, tokenizer and hidden-state bytes as SentenceTransformer[0]."""
    from sentence_transformers import SentenceTransformer

    from gala_core.embeddings import default_model_dir

    tok, bert = tiny.load_bert(default_model_dir())
    st = SentenceTransformer(default_model_dir(), device="cpu").to(torch.float64)
    ref_tok, ref = st.tokenizer, st[0].auto_model
    assert not bert.training and bert.config.to_dict() == ref.config.to_dict()
    for mine, theirs in ((bert.named_parameters(), ref.named_parameters()),
                         (bert.named_buffers(), ref.named_buffers())):
        mine, theirs = dict(mine), dict(theirs)
        assert mine.keys() == theirs.keys()
        for k in mine:
            assert mine[k].dtype == theirs[k].dtype and torch.equal(mine[k], theirs[k]), k
    assert bert.embeddings.word_embeddings.weight.dtype == torch.float64
    texts = ["Put a washed apple in the fridge.", "pick up the CD, then turn on the lamp!", "",
             "x " * 200]
    enc, ref_enc = (t(texts, truncation=True, max_length=128) for t in (tok, ref_tok))
    assert enc == ref_enc and tok.model_max_length == ref_tok.model_max_length
    batch = tok.pad(dict(enc), return_tensors="pt")
    with torch.no_grad():
        got, want = bert(**batch).last_hidden_state, ref(**batch).last_hidden_state
    assert got.numpy().tobytes() == want.numpy().tobytes()


def test_token_states_reuse_the_embedders_bert_once_it_is_loaded(monkeypatch):
    """A text missing from the store loaded sentence-transformers already: the token states run
    on its module 0 (the same bytes, test above), not on a second float64 copy."""
    loaded = tiny.MiniLMText()
    st = loaded.embedder.model  # loads it, as a store miss in encode would
    assert loaded.bert[1] is st[0].auto_model and loaded.bert[0] is st.tokenizer
    monkeypatch.setattr(loaded.embedder, "_model", None)
    fresh = tiny.MiniLMText()
    fresh.embedder = loaded.embedder
    assert fresh.bert[1] is not st[0].auto_model  # not loaded: load_bert's own


def test_token_states_do_not_import_sentence_transformers(tmp_path):
    """A cold featurise's text model: loading it through sentence-transformers cost ~2 s of
    imports the token states do not need (a store miss in encode still loads it)."""
    import os
    import subprocess
    import sys

    code = ("import sys; from gala_core.planning import tiny; "
            "s = tiny.text_encoder('minilm').token_states(['put the mug away'], 16); "
            "assert s[0].shape[1] == 384, s[0].shape; "
            "print('sentence_transformers' in sys.modules)")
    env = {**os.environ, "GALA_CACHE_DIR": str(tmp_path), "HF_HUB_OFFLINE": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out[-1] == "False"


def test_the_cache_entry_streams_its_parts_into_the_same_npz_bytes(tmp_path, monkeypatch):
    """feature_cache._savez with _Parts values (streamed part by part) against np.savez of the
    concatenated arrays: the whole file, byte for byte (zip timestamps held still)."""
    import io
    import zipfile

    monkeypatch.setattr(zipfile.time, "time", lambda: 1_700_000_000.0)
    rng = np.random.default_rng(0)
    feats = [rng.standard_normal((n, 7)).astype(np.float32) for n in (3, 0, 5, 1)]
    codes = [rng.integers(0, 12, (n, m)).astype(np.int8) for n, m in ((2, 3), (0, 0), (4, 1))]
    ints = [np.arange(n) for n in (4, 0, 2)]  # int64, cast by _Parts as save casts them
    arrays = {"mention_feats": feature_cache._Parts(feats, np.float32),
              "mention_feats_len": np.array([p.size for p in feats], np.int64),
              "pointer_codes": feature_cache._Parts(codes, np.int8),
              "mention_index": feature_cache._Parts(ints, np.int32),
              "empty": feature_cache._Parts([], np.int64),
              "header": np.frombuffer(b'{"examples": []}', np.uint8)}
    reference = {k: (np.concatenate([p.reshape(-1) for p in v.parts]) if v.parts
                     else np.zeros(0, v.dtype)) if isinstance(v, feature_cache._Parts) else v
                 for k, v in arrays.items()}
    assert reference["mention_index"].dtype == np.int32
    got, want = io.BytesIO(), io.BytesIO()
    feature_cache._savez(got, arrays)
    np.savez(want, **reference)
    assert got.getvalue() == want.getvalue()
    with np.load(io.BytesIO(got.getvalue())) as z:
        assert z["mention_feats"].tobytes() == np.concatenate(feats).tobytes()


def test_mean_of_flags_is_np_mean():
    """scene_mentions' counterfactual share: count / length for booleans, the same float as
    np.mean (every length to 60, every count), np.mean itself for other values."""
    for n in range(1, 61):
        for k in range(n + 1):
            flags = [True] * k + [False] * (n - k)
            got, want = tiny._mean_of_flags(flags), float(np.mean(flags))
            assert type(got) is float and got.hex() == want.hex(), (n, k)
    floats = [0.1] * 7 + [0.7, 1e-17]
    assert tiny._mean_of_flags(floats).hex() == float(np.mean(floats)).hex()
    assert tiny._mean_of_flags([]) == 0.0


def _tricl_one_mention_at_a_time(record, mentions, cfg):
    """_tricl_features as it was: each mention's block written on its own."""
    out = np.zeros((len(mentions), tiny.tricl_block(cfg)), np.float32)
    at = {oid: k for k, oid in enumerate(record["object_ids"] or [])}
    node, area = record.get("tricl_node") or [], record.get("tricl_area") or []
    own, other = record.get("tricl_membership") or [], record.get("tricl_preferred") or []
    k_dim = cfg.tricl_dim
    for row, m in enumerate(mentions):
        ks = [at[o] for o in m.object_ids if o in at and at[o] < len(node) and node[at[o]]]
        if not ks:
            continue
        if len(ks) == 1:
            k = ks[0]
            out[row, :k_dim] = np.add(node[k], 0.0)
            out[row, k_dim:2 * k_dim] = np.add(area[k], 0.0) if area[k] else 0.0
            out[row, 2 * k_dim] = own[k] or 0.0
            out[row, 2 * k_dim + 1:] = (float(other[k] is not None), 1.0)
            continue
        # several objects: unchanged by the single-object rewrite, so the library's own
        tiny._several_objects_tricl(out, row, ks, node, area, own, other, k_dim)
    return out


def test_tricl_features_of_single_objects_written_together_are_the_same_bytes():
    """Mentions of one TriCL object are written in one assignment: against one mention at a
    time, on values float32 rounds, -0.0, objects without a node, an area or a membership."""
    rng = np.random.default_rng(3)
    k_dim, n_obj = 5, 9
    vec = lambda: [float(x) / 3.0 for x in rng.standard_normal(k_dim)]  # noqa: E731
    node = [vec() for _ in range(n_obj)]
    node[2], node[6] = [], None  # no TriCL node
    node[4][0] = -0.0
    area = [vec() if k % 3 else None for k in range(n_obj)]
    area[5] = []
    record = {"object_ids": [f"o{k}" for k in range(n_obj)], "tricl_node": node,
              "tricl_area": area,
              "tricl_membership": [None if k % 4 == 0 else float(rng.random()) / 7.0
                                   for k in range(n_obj)],
              "tricl_preferred": [None if k % 2 else "e1" for k in range(n_obj)]}
    ids = [["o1"], ["o3"], ["o2"], ["o4", "o5"], ["o0"], ["x"], ["o6"], ["o7"], ["o8"],
           ["o5"], [], ["o1", "o2", "o3"], ["o4"]]
    mentions = [tiny.Mention(f"m{i}", "m", 0, 0, object_ids=o) for i, o in enumerate(ids)]
    cfg = tiny_config(tricl_dim=k_dim)
    want = _tricl_one_mention_at_a_time(record, mentions, cfg)
    got = tiny._tricl_features(record, mentions, cfg)
    assert got.dtype == want.dtype == np.float32 and got.tobytes() == want.tobytes()
    assert np.signbit(want[12, 0]) == np.signbit(got[12, 0]) == False  # noqa: E712
    assert (want[:, -1] == 1.0).sum() == 9  # singles and means both present
