"""Step 3 on small synthetic fixtures: SFT records, the tiny planner, decoding, scoring."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from gala_core.data import schema
from gala_core.data.io import write_table
from gala_core.params import conf_section
from gala_core.planning import tiny
from gala_core.planning.decoding import perceived_problem, select_candidate, sim_config
from gala_core.planning.records import (
    build_record,
    internvl_chat_line,
    parse_knowledge,
    plan_from_text,
    truncate_xml,
)
from tests.support.conf import evaluate_cfg, tiny_config, train_args

XML = ('<hypergraph><area label="kitchen"><object id="cookie.n.01_1" label="cookie">'
       '<attribute counterfactual="true">burnt</attribute>'
       '<attribute counterfactual="false">ontop table.n.02_1</attribute></object>'
       '<object id="table.n.02_1" label="table"><attribute counterfactual="false">inroom '
       'kitchen</attribute></object></area><area label="living_room">'
       '<object id="basket.n.01_1" label="basket"><attribute counterfactual="false">onfloor '
       'floor.n.01_1</attribute></object><object id="basket.n.01_2" label="basket"/></area>'
       '</hypergraph>')
OBJECTS = [
    {"object_id": "cookie.n.01_1", "label": "cookie", "category": "cookie.n.01",
     "attributes": ["burnt", "ontop table.n.02_1"]},
    {"object_id": "table.n.02_1", "label": "table", "category": "table.n.02",
     "attributes": ["inroom kitchen"]},
    {"object_id": "basket.n.01_1", "label": "basket", "category": "basket.n.01",
     "attributes": ["onfloor floor.n.01_1"]},
    {"object_id": "basket.n.01_2", "label": "basket", "category": "basket.n.01",
     "attributes": ["onfloor floor.n.01_1", "not open"]},
]
GOLD = ["walk_to(table)", "grab(cookie)", "walk_to(basket_2)", "place_inside(basket_2, cookie)"]

SFT_CFG = {"knowledge": "refined", "target": "gold_1", "cot": False, "cot_template": "Areas: {areas}",
           "max_context_tokens": 4096, "image_tokens": 256,
           "prompt_template": "{images}{task}\nG_k:\n{knowledge}\nPlan:",
           "prompt_template_none": "{images}{task}\nPlan:"}


def sample(sid="s/a/0/sample_0", split="train", frames=(), task="Put the cookie in a basket."):
    return {"sample_id": sid, "split": split, "variant": "normal", "activity": "a", "task": task,
            "frames": list(frames), "gold_1": GOLD, "gold_2": GOLD}


def records(n=6, knowledge="refined", split="train"):
    cfg = dict(SFT_CFG, knowledge=knowledge)
    xml = XML if knowledge != "none" else ""
    return [build_record(sample(f"s/a{i}/0/sample_0", split, task=f"Put cookie {i} in a basket."),
                         OBJECTS, xml, cfg) for i in range(n)]


# ----------------------------------------------------------------------------- SFT records


def test_parse_knowledge_reads_areas_objects_and_counterfactual_flags():
    objs, problem = parse_knowledge(XML)
    assert problem is None
    cookie = objs[0]
    assert (cookie.object_id, cookie.area, cookie.attributes, cookie.counterfactual) == (
        "cookie.n.01_1", "kitchen", ["burnt", "ontop table.n.02_1"], [True, False])
    assert [o.area for o in objs] == ["kitchen", "kitchen", "living_room", "living_room"]
    assert parse_knowledge("<hypergraph><area>")[1].startswith("knowledge XML unparsable")


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=200))
def test_parse_knowledge_never_raises(text):
    objs, problem = parse_knowledge(text)
    assert isinstance(objs, list) and (problem is None or isinstance(problem, str))


def test_record_has_one_image_placeholder_per_frame_and_the_knowledge():
    rec = build_record(sample(frames=["f/1.png", "f/2.png"]), OBJECTS, XML, SFT_CFG)
    assert rec["prompt"].count("<image>") == 2
    assert "<area label=\"kitchen\">" in rec["prompt"]
    assert rec["target"].splitlines() == GOLD and not rec["truncated"]
    line = internvl_chat_line(rec, "root")
    assert line["image"] == ["f/1.png", "f/2.png"]
    assert [c["from"] for c in line["conversations"]] == ["human", "gpt"]
    text_only = internvl_chat_line(build_record(sample(), OBJECTS, XML, SFT_CFG), "root")
    assert "image" not in text_only and "<image>" not in text_only["conversations"][0]["value"]
    none = build_record(sample(), OBJECTS, "", dict(SFT_CFG, knowledge="none"))
    assert "G_k" not in none["prompt"] and none["knowledge_xml"] == ""


def test_cot_prefix_names_the_areas_and_is_dropped_when_parsing():
    rec = build_record(sample(), OBJECTS, XML, dict(SFT_CFG, cot=True))
    first = rec["target"].splitlines()[0]
    assert first.startswith("Areas:") and "kitchen" in first and "living_room" in first
    assert plan_from_text(rec["target"]) == GOLD


def test_record_over_the_context_is_truncated_and_flagged():
    cfg = dict(SFT_CFG, max_context_tokens=90, image_tokens=10)
    rec = build_record(sample(frames=["f.png"]), OBJECTS, XML, cfg)
    assert rec["truncated"] and rec["n_tokens"] <= 90
    assert any("truncated" in p for p in rec["problems"])
    assert rec["target"].splitlines() == GOLD  # the answer is never cut
    assert rec["knowledge_xml"] == "" or parse_knowledge(rec["knowledge_xml"])[1] is None


def test_truncate_xml_keeps_well_formed_xml():
    cut = truncate_xml(XML, 40)
    objs, problem = parse_knowledge(cut)
    assert problem is None and len(objs) < 4


# ----------------------------------------------------------------------------- tiny planner


def test_mentions_cover_labels_instances_rooms_and_floor():
    ms, _ = tiny.scene_mentions([o["object_id"] for o in OBJECTS], [o["label"] for o in OBJECTS],
                                XML, use_knowledge=True)
    texts = [m.text for m in ms]
    assert texts[:5] == ["cookie", "table", "basket", "basket_1", "basket_2"]
    assert {"kitchen", "floor", "kitchen_floor"} <= set(texts)
    cookie = ms[0]
    assert "burnt" in cookie.knowledge and cookie.area == "kitchen" and cookie.counterfactual == 0.5
    bare, _ = tiny.scene_mentions([o["object_id"] for o in OBJECTS],
                                  [o["label"] for o in OBJECTS], XML, use_knowledge=False)
    assert all(m.knowledge == "" and m.area == "" for m in bare)


def test_plan_round_trips_through_tokens():
    enc = tiny.HashedText()
    ms, _ = tiny.scene_mentions([o["object_id"] for o in OBJECTS], [o["label"] for o in OBJECTS],
                                XML, True)
    tokens, routes, truncated = tiny.encode_plan(GOLD + ["walk_to(table_with_cookie)"], ms,
                                                 enc.encode, 512)
    assert tokens[-1] == tiny.EOS and not truncated
    assert tiny.decode_tokens(tokens, ms) == GOLD + ["walk_to(table)"]
    assert routes == {"exact": 5, "head": 1}
    short, _, cut = tiny.encode_plan(GOLD, ms, enc.encode, 6)
    assert cut and tiny.decode_tokens(short, ms) == GOLD[:2]


def test_grammar_mask_forces_verb_arg_structure():
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    model = tiny.TinyPlanner(cfg).eval()
    ex = tiny.featurise(records(2), cfg, tiny.HashedText(), with_targets=False)
    seqs, logps, hit = model.generate(tiny.collate(ex), max_new_tokens=40, temperature=1.0,
                                      generator=torch.Generator().manual_seed(1))
    checked = 0
    for seq, e, cut in zip(seqs, ex, hit):
        steps = tiny.decode_tokens(seq, e.mentions)
        for step in steps[:-1] if cut else steps:  # a cut plan may end in a bare verb
            verb, args = step.split("(")[0], step[len(step.split("(")[0]) + 1:-1].split(", ")
            assert verb in tiny.VERBS and 1 <= len(args) <= 2
            assert set(args) <= {m.text for m in e.mentions}
            checked += 1
    # an immediate end-of-plan would skip every check above: each sequence must bring steps
    assert checked >= 2 * len(seqs), (checked, [len(s) for s in seqs])


def test_incremental_decoding_matches_the_full_pass():
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    model = tiny.TinyPlanner(cfg).eval()
    ex = tiny.featurise(records(1), cfg, tiny.HashedText(), with_targets=False)
    batch = tiny.collate(ex)
    seqs, logps, _ = model.generate(batch, max_new_tokens=12)
    y = torch.tensor([seqs[0]])
    memory, pad, mentions = model.encode(batch)
    prev = torch.cat([model.bos(1), y[:, :-1]], dim=1)
    full = torch.log_softmax(model.logits(batch, memory, pad, mentions, prev), -1).gather(
        2, y.unsqueeze(-1)).squeeze(-1)
    n = seqs[0].index(0) + 1 if 0 in seqs[0] else len(seqs[0])
    assert n >= 6, seqs[0]  # several decoded tokens are compared, not only an end-of-plan
    assert abs(full[0, :n].mean().item() - logps[0]) < 1e-5


def test_dropping_ended_sequences_changes_no_token_logprob_or_sample(monkeypatch):
    """generate drops the rows that ended from its working batch and decodes ``copies`` from
    one encoding: every token, mean log-prob, truncation flag and the generator's state after
    sampling equal a decoding that keeps every row to the end (the code before)."""
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    model = tiny.TinyPlanner(cfg).eval()
    ex = tiny.featurise(records(6), cfg, tiny.HashedText(), with_targets=False)
    small, big = tiny.collate(ex), tiny.collate(ex * 8)  # 48 rows: drops happen
    drops = []
    keep = tiny._Working.keep

    def counting_keep(self, k):
        drops.append(int((~k).sum()))
        keep(self, k)

    monkeypatch.setattr(tiny._Working, "keep", counting_keep)
    runs = {}
    for name, floor in (("dropping", tiny.MIN_WORKING_ROWS), ("every row", 10 ** 6)):
        monkeypatch.setattr(tiny, "MIN_WORKING_ROWS", floor)
        gen = torch.Generator().manual_seed(3)
        out = model.generate(small, max_new_tokens=40, temperature=1.0, generator=gen,
                             copies=8)
        runs[name] = (out, gen.get_state())
        if name == "dropping":
            assert sum(drops) >= 8, drops  # rows were dropped: the comparison is not vacuous
    gen = torch.Generator().manual_seed(3)
    flat = model.generate(big, max_new_tokens=40, temperature=1.0, generator=gen)
    assert runs["dropping"][0] == runs["every row"][0] == flat
    assert torch.equal(runs["dropping"][1], runs["every row"][1])
    assert torch.equal(runs["dropping"][1], gen.get_state())
    lengths = {s.index(tiny.EOS) if tiny.EOS in s else 40 for s in flat[0]}
    assert len(lengths) >= 4, lengths  # the rows end at different steps


def test_packed_memory_gives_the_loss_and_gradients_of_the_side_by_side_layout():
    """encode packs each example's task tokens and mentions with padding at the end only; the
    encoder has no positions, so the loss and every gradient are those of the layout
    [all task slots | all mention slots] (up to float rounding), and the batch's memory is
    shorter when its longest task and its most mentions are different examples."""
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    model = tiny.TinyPlanner(cfg)
    rs = records(3)
    rs[1]["task"] = "Put the cookie that is on the kitchen table in the second basket now."
    rs[1]["object_ids"], rs[1]["object_labels"] = rs[1]["object_ids"][:1], rs[1]["object_labels"][:1]
    ex = tiny.featurise(rs, cfg, tiny.HashedText())
    batch = tiny.collate(ex)
    n_task, n_ment = batch["task_mask"].sum(1), batch["mention_mask"].sum(1)
    assert int(n_task.argmax()) != int(n_ment.argmax())

    def side_by_side(model, batch):  # the layout before packing
        task = model.task_proj(batch["task"]) + model.segment_emb.weight[0]
        ment = (model.mention_proj(model._mention_feats(batch["mention_feats"]))
                + model.index_emb(batch["mention_index"])
                + model.kind_emb(batch["mention_kind"]) + model.segment_emb.weight[1])
        ment = ment + model._relations(ment, batch["mention_support"])
        ment = ment + model.rank_emb(batch["mention_rank"])
        pad = ~torch.cat([batch["task_mask"], batch["mention_mask"]], dim=1)
        memory = model.encoder(torch.cat([task, ment], dim=1), src_key_padding_mask=pad)
        return memory, pad, memory[:, task.shape[1]:]

    losses, grads = [], []
    for encode in (model.encode, lambda b: side_by_side(model, b)):
        model.zero_grad()
        memory, pad, mentions = encode(batch)
        target = batch["target"]
        prev = torch.cat([model.bos(len(target)), target[:, :-1].clamp(min=0)], dim=1)
        logp = torch.log_softmax(model.logits(batch, memory, pad, mentions, prev), -1)
        valid = target != -100
        loss = -logp.gather(2, target.clamp(min=0).unsqueeze(-1)).squeeze(-1)[valid].mean()
        loss.backward()
        losses.append(loss.detach())
        grads.append([p.grad.clone() for p in model.parameters() if p.grad is not None])
        if encode is model.encode:
            assert memory.shape[1] == int((n_task + n_ment).max()) < \
                batch["task"].shape[1] + batch["mention_feats"].shape[1]
            assert torch.equal(loss, model(batch).detach())
    assert torch.allclose(losses[0], losses[1], atol=1e-6)
    assert len(grads[0]) == len(grads[1]) > 20
    assert all(torch.allclose(a, b, atol=1e-5, rtol=1e-4) for a, b in zip(*grads))


def test_the_text_table_projects_each_distinct_text_once_as_the_full_projection_would():
    """collate's table holds each distinct label / knowledge / area text once (zeros first);
    gathered back it is the mention features' text columns exactly, and the projection
    through it gives mention_proj's output and weight gradients (up to float rounding)."""
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    model = tiny.TinyPlanner(cfg)
    ex = tiny.featurise(records(4), cfg, tiny.HashedText())
    batch = tiny.collate(ex)
    table, index = batch["mention_texts"], batch["mention_text_index"]
    slots = int(batch["mention_mask"].sum()) * 3
    texts = int(index.max())  # rows 1..texts; zeros after them up to MIN_WORKING_ROWS
    assert 1 < texts < slots  # the records share texts: fewer rows than text slots
    assert len(table) == max(texts + 1, tiny.MIN_WORKING_ROWS) and not table[texts + 1:].any()
    assert not table[0].any() and not index[~batch["mention_mask"]].any()
    assert len(torch.unique(table[1:texts + 1], dim=0)) == texts
    gathered = table[index].reshape(*index.shape[:2], -1)
    assert torch.equal(gathered, batch["mention_feats"][..., :3 * cfg.text_dim])
    plain = {k: v for k, v in batch.items() if k not in ("mention_texts", "mention_text_index")}
    outs, grads = [], []
    for b in (batch, plain):
        model.zero_grad()
        out = model._project_mentions(b)
        (out * torch.randn(out.shape, generator=torch.Generator().manual_seed(1))).sum().backward()
        outs.append(out.detach())
        grads.append((model.mention_proj.weight.grad.clone(), model.mention_proj.bias.grad.clone()))
    assert torch.allclose(outs[0], outs[1], atol=1e-6)
    assert grads[0][0].abs().sum() > 0
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(*grads))


def test_plan_length_groups_cover_each_row_once_and_pad_fewer_positions():
    lengths = torch.tensor([3] * 20 + [30] * 20)[torch.randperm(40, generator=torch.Generator()
                                                                 .manual_seed(0))]
    groups = tiny.plan_length_groups(lengths)
    assert len(groups) == 2 and sorted(torch.cat(groups).tolist()) == list(range(40))
    assert all(len(g) >= 16 and torch.equal(lengths[g], lengths[g].sort().values)
               for g in groups)
    padded = sum(len(g) * int(lengths[g].max()) for g in groups)
    assert padded == 20 * 3 + 20 * 30 < 40 * 30
    assert len(tiny.plan_length_groups(lengths[:31])) == 1  # too few rows for two groups
    assert len(tiny.plan_length_groups(torch.full((40,), 7))) == 1  # nothing to save


def test_decoding_in_plan_length_groups_gives_the_loss_and_gradients_of_one_batch():
    """forward decodes the rows in groups of similar plan length, each padded to its own
    longest plan and memory: the loss and every gradient are the whole batch's."""
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    model = tiny.TinyPlanner(cfg)
    rs = records(40)
    for i, r in enumerate(rs):
        r["target_plan"] = r["target_plan"][:1 + i % 3 * 2]  # 1, 3 or 5 steps
    batch = tiny.collate(tiny.featurise(rs, cfg, tiny.HashedText()))
    target = batch["target"]
    valid = target != -100
    assert len(tiny.plan_length_groups(valid.sum(1))) == 2

    def one_batch():  # the mean token cross-entropy of all rows, decoded at once
        memory, pad, mentions = model.encode(batch)
        prev = torch.cat([model.bos(len(target)), target[:, :-1].clamp(min=0)], dim=1)
        logp = torch.log_softmax(model.logits(batch, memory, pad, mentions, prev), -1)
        return -logp.gather(2, target.clamp(min=0).unsqueeze(-1)).squeeze(-1)[valid].mean()

    losses, grads = [], []
    for loss_of in (lambda: model(batch), one_batch):
        model.zero_grad()
        loss = loss_of()
        loss.backward()
        losses.append(loss.detach())
        grads.append([p.grad.clone() for p in model.parameters() if p.grad is not None])
    assert torch.allclose(losses[0], losses[1], atol=1e-6)
    assert len(grads[0]) == len(grads[1]) > 20
    assert all(torch.allclose(a, b, atol=1e-6, rtol=1e-4) for a, b in zip(*grads))


@pytest.mark.parametrize("training", [True, False])
def test_the_planners_own_layers_compute_what_the_torch_layers_do(training):
    """_encoder_layer / _decoder_layer run nn.Transformer{En,De}coderLayer's pre-norm equations
    on the layers' own weights: the same outputs (padding rows aside) and gradients."""
    torch.manual_seed(0)
    enc = nn.TransformerEncoderLayer(32, 4, 64, 0.0, batch_first=True, norm_first=True)
    dec = nn.TransformerDecoderLayer(32, 4, 64, 0.0, batch_first=True, norm_first=True)
    enc.train(training), dec.train(training)
    x = torch.randn(5, 9, 32, requires_grad=True)
    y = torch.randn(5, 6, 32, requires_grad=True)
    pad = torch.zeros(5, 9, dtype=torch.bool)
    pad[:, 7:] = True
    pad[0, 2:] = True
    causal = torch.triu(torch.ones(6, 6, dtype=torch.bool), diagonal=1)
    pairs = [(enc(x, src_key_padding_mask=pad)[~pad], tiny._encoder_layer(enc, x, pad)[~pad]),
             (dec(y, x, tgt_mask=causal, memory_key_padding_mask=pad),
              tiny._decoder_layer(dec, y, x, pad))]
    for (ref, own), params in zip(pairs, (list(enc.parameters()), list(dec.parameters()))):
        assert torch.allclose(ref, own, atol=1e-6)
        weights = torch.randn(ref.shape, generator=torch.Generator().manual_seed(2))
        g_ref = torch.autograd.grad((ref * weights).sum(), [x] + params, retain_graph=True)
        g_own = torch.autograd.grad((own * weights).sum(), [x] + params, retain_graph=True)
        assert all(torch.allclose(a, b, atol=1e-5, rtol=1e-4) for a, b in zip(g_ref, g_own))


def test_rows_to_keep_leaves_a_floor_of_rows():
    ended = torch.tensor([True] * 20 + [False] * 3)
    keep = tiny._rows_to_keep(ended)
    assert int(keep.sum()) == tiny.MIN_WORKING_ROWS
    assert keep[20:].all() and keep[:tiny.MIN_WORKING_ROWS - 3].all()
    many = torch.tensor([True, False] * 20)
    assert torch.equal(tiny._rows_to_keep(many), ~many)


def test_precomputed_teacher_forcing_gives_the_same_loss_and_gradients():
    """featurise's grammar states and pointer codes (padded by collate) are what the model
    would derive from the targets at every step: same logits, loss and gradients."""
    torch.manual_seed(0)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    model = tiny.TinyPlanner(cfg)
    rs = records(4)
    rs[1]["target_plan"] = rs[1]["target_plan"][:2]  # shorter targets: padded positions
    rs[2]["target_plan"] = rs[2]["target_plan"][:1]
    ex = tiny.featurise(rs, cfg, tiny.HashedText())
    assert all(e.pointer_codes.shape == (len(e.target), len(e.mentions)) for e in ex)
    assert len({len(e.target) for e in ex}) == 3
    batch = tiny.collate(ex)
    derived = {k: v for k, v in batch.items() if k not in ("target_states", "pointer_codes")}
    losses, grads = [], []
    for b in (batch, derived):
        model.zero_grad()
        loss = model(b)
        loss.backward()
        losses.append(loss.detach())
        grads.append([p.grad.clone() for p in model.parameters() if p.grad is not None])
    assert torch.equal(losses[0], losses[1])
    assert all(torch.equal(a, b) for a, b in zip(*grads))


def test_tiny_planner_learns_the_training_plans(tmp_path):
    """A few hundred steps on six records: the loss falls and greedy decoding writes the plan."""
    from gala_core.planning.train import train

    torch.manual_seed(0)
    cfg = tiny_config(d_model=48, heads=2, dropout=0.0, text_encoder="hashed")
    data = tiny.featurise(records(6), cfg, tiny.HashedText())
    args = train_args(epochs=60, lr=3e-3, global_batch_size=6, per_device_batch_size=6,
                     warmup_ratio=0.0, resume="never")
    result = train(tiny.TinyPlanner(cfg), data, tiny.collate, lambda m, b: m(b), args,
                   checkpoint_dir=tmp_path / "ck", live_dir=tmp_path / "live", hash_extra={},
                   progress=False)
    assert result["losses"][-1] < 0.1 * result["losses"][0]
    model = result["model"].eval()
    seqs, _, _ = model.generate(tiny.collate(data[:1]))
    assert tiny.decode_tokens(seqs[0], data[0].mentions) == GOLD
    tiny.save_model(model, tmp_path / "model", {"knowledge": "refined"})
    loaded, meta = tiny.load_model(tmp_path / "model")
    again, _, _ = loaded.generate(tiny.collate(data[:1]))
    assert again == seqs and meta["knowledge"] == "refined"
    assert (tmp_path / "live" / "plots" / "metrics" / "train" / "loss.tsv").exists()


def test_dvclive_gets_one_row_per_step_and_the_last_step_in_its_summary(tmp_path):
    """The summary is rewritten at epoch ends, checkpoints and the last step only (dvclive's
    per-step sync rereads every row): the files are those of a sync at every step."""
    from dvclive import Live

    from gala_core.planning.train import train

    torch.manual_seed(0)
    cfg = tiny_config(d_model=16, heads=2, dropout=0.0, text_encoder="hashed")
    data = tiny.featurise(records(6), cfg, tiny.HashedText())
    # 3 steps an epoch, a checkpoint at step 4, stopped mid-epoch at step 8
    args = train_args(epochs=5, lr=3e-3, global_batch_size=2, per_device_batch_size=2,
                      warmup_ratio=0.0, resume="never", max_steps=8, save_every_steps=4)
    result = train(tiny.TinyPlanner(cfg), data, tiny.collate, lambda m, b: m(b), args,
                   checkpoint_dir=tmp_path / "ck", live_dir=tmp_path / "live", hash_extra={},
                   progress=False)
    plots = tmp_path / "live" / "plots" / "metrics" / "train"
    rows = [line.split("\t") for line in (plots / "loss.tsv").read_text().splitlines()[1:]]
    assert [int(r[0]) for r in rows] == list(range(8)) and result["steps"] == 8
    assert [float(r[1]) for r in rows] == pytest.approx(result["losses"])
    lrs = [float(line.split("\t")[1])
           for line in (plots / "lr.tsv").read_text().splitlines()[1:]]
    # the reference: the same values logged with a sync at every step
    with Live(str(tmp_path / "every-step"), save_dvc_exp=False, dvcyaml=None) as live:
        for loss, lr in zip(result["losses"], lrs):
            live.log_metric("train/loss", loss, timestamp=False)
            live.log_metric("train/lr", lr, timestamp=False)
            live.next_step()
    files = sorted(p.relative_to(tmp_path / "live")
                   for p in (tmp_path / "live").rglob("*") if p.is_file())
    assert len(files) == 3  # metrics.json and the two plots: the loop below checks each
    for rel in files:
        assert (tmp_path / "live" / rel).read_bytes() == \
            (tmp_path / "every-step" / rel).read_bytes(), rel
    summary = json.loads((tmp_path / "live" / "metrics.json").read_text())
    assert summary["step"] == 7


def test_load_model_names_the_missing_folder(tmp_path):
    from gala_core.errors import GalaError

    with pytest.raises(GalaError, match="no tiny planner here"):
        tiny.load_model(tmp_path / "nothing")


# ------------------------------------------------------------------ verifier-guided selection


def test_perceived_problem_and_selection_never_need_the_goal():
    problem = perceived_problem("s", OBJECTS)
    assert problem.objects["floor.n.01_1"] == "floor.n.01"
    assert any(not lit.positive and lit.atom.predicate == "open" for lit in problem.init)
    from gala_core.embeddings import shared_embedder

    cfg = sim_config({"evaluate": evaluate_cfg()})
    good = ["walk_to(table)", "grab(cookie)", "walk_to(basket_1)",
            "place_inside(basket_1, cookie)"]
    bad = ["grab(spaceship)", "walk_to(moon)"]
    best, scores = select_candidate([(bad, -0.1), (good, -2.0)], problem, cfg, shared_embedder())
    assert best == 1 and scores[1] > scores[0]


# ----------------------------------------------------------------------- bad output, scoring


def test_plan_problem_flags_empty_and_unparsable():
    from gala_core.pipeline.predict import plan_problem

    assert plan_problem("", [], False) == "empty output"
    assert plan_problem("I cannot help", ["I cannot help"], False).startswith("unparsable")
    assert plan_problem("grab(x)", ["grab(x)"], True) == "truncated at max_new_tokens"
    assert plan_problem("grab(x)", ["grab(x)"], False) is None


def test_empty_and_unparsable_predictions_are_scored_not_dropped(tmp_path, actplan_root):
    """Rows with no plan or garbage get Exec 0 in the planner metrics, never vanish."""
    from gala_core.benchmarks.actplan1k.dataset import load_instances
    from gala_core.evaluation.planner_rows import score_predictions

    samples, _ = load_instances(actplan_root, progress=False)
    val = [s for s in samples if s["split"] == "val" and s["bddl_ok"]][:3]
    rows = []
    for s, plan, problem in zip(val, [[], ["I cannot help"], list(s_gold(val[2]))],
                                ["empty output", "unparsable: no verb(args) step", None]):
        rows.append({"sample_id": s["sample_id"], "plan": plan, "planner": "tiny",
                     "decoding": "greedy", "problem": problem, "raw_output": None,
                     "mean_logprob": None, "perceived_exec": None, "n_candidates": 1,
                     "source_id": None})
    write_table(rows, tmp_path / "val.parquet", schema.PREDICTIONS)
    cfg = evaluate_cfg(reference="gold_1")
    metrics, titled, lines = score_predictions(val, tmp_path, cfg, progress=False)
    cell = metrics["planner"]["val"]
    assert cell["all"]["n"] == 3 and cell["with_problem"] == 2
    assert 0 < cell["all"]["exec"] < 0.67  # two zeros and one gold plan
    assert "planner.val" in lines[0]
    assert pq.read_table(tmp_path / "val.parquet").num_rows == 3
    json.dumps(metrics)


def s_gold(s):
    return s["gold_1"]


# ------------------------------------------------------------------ stages: bad input, summary


def _sft_inputs(tmp_path):
    samples = []
    for i, split in enumerate(["train", "train", "val"]):
        s = {f.name: None for f in schema.SAMPLES}
        s.update(sample(f"sc/act{i}/0/sample_0", split), scene="sc", variant_index=0,
                 split_source="activities.txt", gpt4v_plan=[], gemini_plan=[], bddl="",
                 bddl_ok=True, sources=["jsonl"], warnings=[], problems=[],
                 task="Put the cookie in a basket. " * (60 if i == 1 else 1))
        samples.append(s)
    write_table(samples, tmp_path / "samples.parquet", schema.SAMPLES)
    objs = [{**o, "sample_id": s["sample_id"], "frame": None, "bbox": None, "x": 0.0, "y": 0.0,
             "score": 1.0, "backend": "scene_graph"} for s in samples for o in OBJECTS]
    write_table(objs, tmp_path / "objects.parquet", schema.OBJECTS)
    know = [{"sample_id": s["sample_id"], "hypergraph_xml": XML, "knowledge_xml": XML,
             "n_areas": 2, "n_moved": 0, "n_merged": 0, **_knowledge_row(0)} for s in samples]
    write_table(know, tmp_path / "knowledge.parquet", schema.KNOWLEDGE)
    params = {"dataset": {"root": str(tmp_path)}, "sft": dict(SFT_CFG, max_context_tokens=300)}
    return params


def test_sft_build_writes_records_chat_files_and_counts_truncation(tmp_path, capsys):
    from gala_core.pipeline.sft_build import sft_build

    params = _sft_inputs(tmp_path)
    stats = sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
                      tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)
    assert stats["splits"]["train"]["records"] == 2 and stats["truncated"] == 1
    out = capsys.readouterr().out
    assert "[sft-build]" in out and "1 truncated to sft.max_context_tokens=300" in out
    meta = json.loads((tmp_path / "sft/internvl/meta.json").read_text())
    assert meta["actplan1k_val"]["length"] == 1
    lines = (tmp_path / "sft/internvl/train.jsonl").read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["id"] == "sc/act0/0/sample_0"
    # the refined G_k hands TriCL's per-object outputs to the records, Step 1's XML does not
    train = pq.read_table(tmp_path / "sft" / "train.parquet").to_pylist()
    assert train[0]["tricl_membership"] == pytest.approx([0.9, 0.4, 0.8, None])
    assert len(train[0]["tricl_node"][0]) == 4 and train[0]["tricl_node"][3] is None
    cost = stats["gk_tokens"]
    assert cost["per_record_mean"] > 0 and cost["memberships_mean"] == 0  # XML without d=
    params["sft"]["knowledge"] = "hypergraph"
    sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
              tmp_path / "knowledge.parquet", tmp_path / "sft_h", progress=False)
    plain = pq.read_table(tmp_path / "sft_h" / "train.parquet").to_pylist()
    assert plain[0]["tricl_membership"] == [] and plain[0]["tricl_node"] == []


def test_sft_build_without_g_k_is_a_clear_error(tmp_path):
    from gala_core.errors import GalaError
    from gala_core.pipeline.sft_build import sft_build

    params = _sft_inputs(tmp_path)
    with pytest.raises(GalaError, match="G_k not found.*tricl-encode"):
        sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
                  tmp_path / "nothing.parquet", tmp_path / "sft", progress=False)
    params["sft"]["knowledge"] = "everything"
    with pytest.raises(GalaError, match="sft.knowledge must be one of"):
        sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
                  tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)


def test_finetune_internvl_with_a_missing_model_path_says_how_to_fix_it(tmp_path):
    from gala_core.errors import GalaError
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.sft_build import sft_build

    params = _sft_inputs(tmp_path)
    sft_build(params, tmp_path / "samples.parquet", tmp_path / "objects.parquet",
              tmp_path / "knowledge.parquet", tmp_path / "sft", progress=False)
    params["finetune"] = conf_section("finetune", ["finetune=internvl"])
    params["finetune"].update(launcher=None)
    params["finetune"]["internvl"]["model_path"] = str(tmp_path / "InternVL3-8B-hf")
    with pytest.raises(GalaError, match="InternVL model folder not found.*huggingface-cli"):
        finetune(params, tmp_path / "sft", tmp_path / "ft", progress=False)
    params["finetune"]["launcher"] = str(tmp_path / "no_such_accelerate.yaml")
    with pytest.raises(GalaError, match="accelerate config not found"):
        finetune(params, tmp_path / "sft", tmp_path / "ft", script="x.py", progress=False)


# -------------------------------------------------- TriCL's outputs in the planner's features


def _knowledge_row(seed: int, dim: int = 4) -> dict:
    rng = np.random.default_rng(seed)
    ids = [o["object_id"] for o in OBJECTS[:3]]  # the second basket has no TriCL node
    return {"object_ids": ids, "object_areas": ["e0", "e0", "e1"],
            "membership": [0.9, 0.4, 0.8], "preferred_area": [None, "e1", None],
            "preferred_score": [None, 0.7, None],
            "node_features": rng.normal(size=(3, dim)).astype(np.float32).tolist(),
            "area_features": rng.normal(size=(3, dim)).astype(np.float32).tolist()}


def test_tricl_outputs_reach_the_tiny_planners_mention_features():
    cfg = tiny_config(text_encoder="hashed")
    base = build_record(sample(), OBJECTS, XML, SFT_CFG)
    assert base["tricl_node"] == [] and tiny.tricl_width([base]) == 0
    with_a = build_record(sample(), OBJECTS, XML, SFT_CFG, knowledge_row=_knowledge_row(0))
    assert with_a["tricl_membership"] == [0.9, 0.4, 0.8, None]
    assert with_a["tricl_preferred"] == [None, 0.7, None, None]
    assert tiny.tricl_width([with_a]) == 4
    cfg = replace(cfg, tricl_dim=4)
    enc = tiny.HashedText()
    (a,) = tiny.featurise([with_a], cfg, enc)
    (b,) = tiny.featurise([build_record(sample(), OBJECTS, XML, SFT_CFG,
                                        knowledge_row=_knowledge_row(1))], cfg, enc)
    width = 3 * cfg.text_dim + 2 + tiny.N_FLAGS
    assert a.mention_feats.shape[1] == width + 2 * 4 + 3
    assert np.array_equal(a.mention_feats[:, :width], b.mention_feats[:, :width])
    assert not np.array_equal(a.mention_feats[:, width:], b.mention_feats[:, width:])
    cookie = next(i for i, m in enumerate(a.mentions) if m.text == "cookie")
    table = next(i for i, m in enumerate(a.mentions) if m.text == "table")
    assert a.mention_feats[cookie, width + 8:].tolist() == pytest.approx([0.9, 0.0, 1.0])
    assert a.mention_feats[table, width + 8:].tolist() == pytest.approx([0.4, 1.0, 1.0])
    lone = next(i for i, m in enumerate(a.mentions) if m.text == "basket_2")
    assert not a.mention_feats[lone, width:].any()  # no TriCL node: no TriCL feature
    model = tiny.TinyPlanner(cfg)
    assert model.mention_proj.in_features == width + 2 * 4 + 3
    assert model(tiny.collate([a])).isfinite()


def _tricl_examples(dim: int = 4):
    cfg = replace(tiny_config(text_encoder="hashed"), tricl_dim=dim)
    enc = tiny.HashedText()
    records = [build_record(sample(), OBJECTS, XML, SFT_CFG, knowledge_row=_knowledge_row(k, dim))
               for k in range(3)]
    return cfg, tiny.featurise(records, cfg, enc)


def test_standardise_scales_the_tricl_block_by_trains_mentions_with_a_node(tmp_path):
    cfg, examples = _tricl_examples()
    cfg = replace(cfg, tricl_norm="standardise")
    block = tiny.tricl_block(cfg)
    model = tiny.TinyPlanner(cfg)
    rows = np.concatenate([e.mention_feats[:, -block:] for e in examples])
    with_node = rows[rows[:, -1] == 1, :-1].astype(np.float64)
    assert 0 < len(with_node) < len(rows)  # rooms and the lone basket have no node
    model.fit_tricl_scale(examples)
    std = with_node.std(axis=0)
    std[std == 0] = 1.0
    assert model.tricl_mean.numpy() == pytest.approx(with_node.mean(axis=0), abs=1e-5)
    assert model.tricl_scale.numpy() == pytest.approx(std, abs=1e-5)
    feats = torch.as_tensor(examples[0].mention_feats)
    out = model._mention_feats(feats).numpy()
    has = feats[:, -1].numpy() == 1
    assert np.array_equal(out[:, :-block], feats[:, :-block].numpy())  # text columns untouched
    assert out[has, -block:-1] == pytest.approx(
        (feats[has, -block:-1].numpy() - with_node.mean(axis=0)) / std, abs=1e-4)
    assert not out[~has, -block:].any()  # no node: still no TriCL feature
    # the statistics are part of the saved model: predict reads train's, not its own
    tiny.save_model(model, tmp_path / "m", {})
    loaded, _ = tiny.load_model(tmp_path / "m")
    assert torch.equal(loaded.tricl_scale, model.tricl_scale)
    assert torch.equal(loaded._mention_feats(feats), model._mention_feats(feats))
    assert model(tiny.collate(examples)).isfinite()


def test_layernorm_and_none_and_a_bad_setting():
    cfg, examples = _tricl_examples()
    feats = torch.as_tensor(examples[0].mention_feats)
    plain = tiny.TinyPlanner(replace(cfg, tricl_norm="none"))
    assert torch.equal(plain._mention_feats(feats), feats)
    assert not hasattr(plain, "tricl_ln") and not hasattr(plain, "tricl_mean")
    ln = tiny.TinyPlanner(replace(cfg, tricl_norm="layernorm"))
    block = tiny.tricl_block(cfg)
    out = ln._mention_feats(feats).detach().numpy()
    has = feats[:, -1].numpy() == 1
    vals = out[has, -block:-1]  # at initialisation: zero mean, unit variance per mention
    assert vals.mean(axis=1) == pytest.approx(0.0, abs=1e-5)
    assert vals.std(axis=1) == pytest.approx(1.0, abs=1e-2)
    assert not out[~has, -block:].any()
    assert ln(tiny.collate(examples)).isfinite()
    # without TriCL features there is nothing to scale
    bare = tiny.TinyPlanner(replace(cfg, tricl_dim=0, tricl_norm="layernorm"))
    assert not hasattr(bare, "tricl_ln")
    from gala_core.errors import ConfigError

    with pytest.raises(ConfigError, match="finetune.tiny.tricl_norm must be one of none, "
                                          "standardise, layernorm, got 'whiten'"):
        tiny.TinyPlanner(replace(cfg, tricl_norm="whiten"))
