"""Joint training (finetune.joint): the planner's loss reaches TriCL's encoder, the finetune
stage saves that encoder beside the planner, and predict reads its TriCL block from it."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from gala_core.data import schema
from gala_core.data.io import write_table
from gala_core.planning import joint, tiny
from tests.test_planning import SFT_CFG
from tests.test_tricl import hash_embed, run_stage, stage_params, synthetic_project

GOLD = ["walk_to(sink)", "grab(cup)", "walk_to(table)", "place_on_top(cup, table)"]
# one candidate per threshold: G_k keeps Step 1's areas, which joint training reads too
NO_REFINEMENT = {"move_below": [0.0], "move_margin": [0.1], "merge_cosine": [1.01], "folds": 3,
                 "scores": "unmasked"}


@pytest.fixture
def project(tmp_path):
    """Step 1's artifacts of 12 small scenes, tricl-encode's outputs on them, the SFT records
    (sft.knowledge refined) and params for a small tiny planner with joint training on."""
    from gala_core.pipeline.sft_build import sft_build

    paths = synthetic_project(tmp_path)
    samples = pq.read_table(paths["samples"]).to_pylist()
    for k, s in enumerate(samples):
        s.update(task=f"Put the cup from the sink on the table ({k}).", gold_1=GOLD,
                 gold_2=GOLD, variant="normal")
    write_table(samples, paths["samples"], schema.SAMPLES)
    params = stage_params(epochs=2, knowledge=NO_REFINEMENT)
    run_stage(paths, tmp_path / "tricl", params)
    params["sft"] = dict(SFT_CFG)
    params["dataset"] = {**params["dataset"], "root": str(tmp_path)}
    sft_build(params, paths["samples"], paths["objects"], tmp_path / "tricl" / "knowledge.parquet",
              tmp_path / "sft", progress=False)
    ft = params["finetune"]
    ft.update(max_steps=6, epochs=3, resume="never", num_threads=1, global_batch_size=4,
              per_device_batch_size=4, save_every_steps=0)
    ft["tiny"].update(d_model=32, heads=2, dropout=0.0, text_encoder="hashed")
    ft["joint"] = {"enabled": True, "tricl_weight": 0.5}
    graphs = {"objects": paths["objects"], "hyperedges": paths["hyperedges"],
              "incidence": paths["incidence"], "areas": paths["areas"],
              "scores": paths["attribute_scores"], "samples": paths["samples"]}
    return params, graphs, tmp_path


def _finetune(params, graphs, root, out):
    from gala_core.pipeline.finetune import finetune

    return finetune(params, root / "sft", root / out, progress=False, graphs=graphs,
                    tricl_checkpoint=root / "tricl" / "encoder.pt", embed=hash_embed)


def _train_records(root):
    return [r for r in pq.read_table(root / "sft" / "train.parquet").to_pylist()
            if r["target_plan"]]


def _encoder_state(root):
    return torch.load(root / "tricl" / "encoder.pt", weights_only=True)["state_dict"]


def test_the_live_block_starts_at_the_features_tricl_encode_wrote(project):
    """Before any step, the live TriCL block equals the records' columns (tricl-encode's PCA
    of the same encoder's w_i and d_j, D's scores): joint training starts where the planner
    trained alone starts."""
    params, graphs, root = project
    records = _train_records(root)
    cfg = tiny.TinyConfig(**{**tiny.TinyConfig.from_params(params["finetune"]["tiny"]).__dict__,
                             "tricl_dim": tiny.tricl_width(records)})
    examples = tiny.featurise(records, cfg, tiny.HashedText())
    fixed = [e.mention_feats.copy() for e in examples]
    model, items, scenes = joint.build(tiny.TinyPlanner(cfg), examples, records,
                                       root / "tricl" / "encoder.pt", graphs,
                                       joint.JointParams(enabled=True, tricl_weight=0.5), 0,
                                       hash_embed)
    batch = joint.collate_items(items, scenes)
    with torch.no_grad():
        live = joint.splice_block(batch["mention_feats"], model.joint.block(batch)).numpy()
    block = tiny.tricl_block(cfg)
    with_node = 0
    for b, f in enumerate(fixed):
        n = len(f)
        np.testing.assert_allclose(live[b, :n, :-block], f[:, :-block])  # text columns kept
        # PCA signs and 5-decimal rounding aside, the same numbers
        np.testing.assert_allclose(np.abs(live[b, :n, -block:]), np.abs(f[:, -block:]),
                                   atol=2e-4)
        with_node += int(f[:, -1].sum())
    assert with_node > 0 and np.abs(live[..., -block:-3]).max() > 1e-3  # not all zeros


def test_the_planner_loss_moves_the_encoder_and_predict_reads_it(project):
    params, graphs, root = project
    start = _encoder_state(root)
    # λ = 0: only the plan loss trains, and still the encoder moves
    params["finetune"]["joint"]["tricl_weight"] = 0.0
    stats = _finetune(params, graphs, root, "ft0")
    model_dir = root / "ft0" / "model"
    trained = joint.load_joint(model_dir)
    assert stats["joint"]["tricl_weight"] == 0.0 and stats["steps"] == 6
    moved = {k: float((trained.tricl.state_dict()[k] - v).abs().max()) for k, v in start.items()}
    # the encoder's weights (f_θ: what w_i and d_j come from) moved, every layer of it
    layers = {k.split(".")[2] for k in start if k.startswith("encoder.layers.")}
    for layer in layers:
        assert max(v for k, v in moved.items()
                   if k.startswith(f"encoder.layers.{layer}.")) > 1e-4, layer
    assert (root / "tricl" / "encoder.pt").is_file()

    # predict: the TriCL block comes from the saved encoder; change it and the block changes
    from safetensors.torch import load_file, save_file

    from gala_core.pipeline.predict import TinyRunner

    val = [r for r in pq.read_table(root / "sft" / "val.parquet").to_pylist()]
    block = tiny.tricl_block(trained_cfg := tiny.load_model(model_dir)[0].cfg)
    before = [e.mention_feats for e in TinyRunner(model_dir, params, graphs, hash_embed)
              .prepare(val)]
    plain = tiny.featurise(val, trained_cfg, tiny.HashedText(), with_targets=False)
    assert any(not np.allclose(a[:, -block:-1], p.mention_feats[:, -block:-1], atol=1e-4)
               for a, p in zip(before, plain))  # not the records' columns: the trained encoder's
    state = load_file(str(model_dir / joint.JOINT_WEIGHTS))
    state["tricl.encoder.acts.0.weight"] = state["tricl.encoder.acts.0.weight"] + 0.5
    save_file(state, str(model_dir / joint.JOINT_WEIGHTS))
    after = [e.mention_feats for e in TinyRunner(model_dir, params, graphs, hash_embed)
             .prepare(val)]
    assert any(not np.allclose(a[:, -block:-1], b[:, -block:-1]) for a, b in zip(before, after))
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a[:, :-block], b[:, :-block])
        np.testing.assert_array_equal(a[:, -1], b[:, -1])
    with pytest.raises(Exception, match="trained jointly with TriCL"):
        TinyRunner(model_dir, params, None)


def test_joint_off_trains_the_planner_alone(project):
    """Off, the planner reads the records' fixed columns: no encoder is saved, and another
    encoder.pt gives the same planner bytes."""
    params, graphs, root = project
    params["finetune"]["joint"]["enabled"] = False
    stats = _finetune(params, graphs, root, "a")
    assert "joint" not in stats and joint.load_joint(root / "a" / "model") is None
    assert not (root / "a" / "model" / joint.JOINT_WEIGHTS).exists()
    state = torch.load(root / "tricl" / "encoder.pt", weights_only=True)
    state["state_dict"] = {k: v + 1.0 for k, v in state["state_dict"].items()}
    torch.save(state, root / "tricl" / "encoder.pt")
    _finetune(params, graphs, root, "b")
    assert (root / "a" / "model" / "model.safetensors").read_bytes() == \
        (root / "b" / "model" / "model.safetensors").read_bytes()


def test_the_tricl_term_adds_its_gradient(project):
    """λ L_TriCL is part of the loss: the same batch gives another encoder gradient at λ 0.5
    than at λ 0, and the plan loss alone already reaches the encoder."""
    params, graphs, root = project
    records = _train_records(root)
    cfg = tiny.TinyConfig(**{**tiny.TinyConfig.from_params(params["finetune"]["tiny"]).__dict__,
                             "tricl_dim": tiny.tricl_width(records)})
    examples = tiny.featurise(records, cfg, tiny.HashedText())
    grads = {}
    for weight in (0.0, 0.5):
        torch.manual_seed(0)
        model, items, scenes = joint.build(tiny.TinyPlanner(cfg), examples, records,
                                           root / "tricl" / "encoder.pt", graphs,
                                           joint.JointParams(enabled=True, tricl_weight=weight),
                                           0, hash_embed)
        loss = model(joint.collate_items(items[:4], scenes))
        loss.backward()
        grads[weight] = torch.cat([p.grad.reshape(-1) for p in
                                   model.joint.tricl.encoder.parameters() if p.grad is not None])
        assert "tricl" in model.last_terms or weight == 0.0
    assert grads[0.0].abs().max() > 0
    assert not torch.allclose(grads[0.0], grads[0.5])


def test_joint_params_are_read_and_checked():
    assert joint.JointParams.from_params({"enabled": True, "tricl_weight": 0.5}).tricl_weight == 0.5
    with pytest.raises(Exception, match="tricl_weight must be >= 0"):
        joint.JointParams.from_params({"enabled": True, "tricl_weight": -1.0})
    with pytest.raises(Exception, match="enabled"):
        joint.JointParams.from_params({"tricl_weight": 0.5})
