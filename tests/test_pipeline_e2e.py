"""End to end: `dvc repro` in a temporary git repo on the real data, caching, param tracking."""

from __future__ import annotations

import json
import subprocess
import sys

import polars as pl
import pytest
import yaml

from tests.conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
from scratch_project import make_scratch_project, run  # noqa: E402

pytestmark = pytest.mark.slow


def _run(args, cwd, env, check=True):
    if check:
        return run(args, cwd, env)
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)


def _tiny_planner_sizes(dest, env):
    """Steps 2 and 3 at test sizes: a 2-epoch, 32-wide TriCL, a 1-epoch, 32-wide tiny planner,
    2 sampled candidates; and, if no stage writes G_k, an empty knowledge table as the source
    DVC expects."""
    tiny_conf = dest / "conf/finetune/tiny.yaml"
    cfg = yaml.safe_load(tiny_conf.read_text())
    cfg.update(epochs=1, save_every_steps=0)
    cfg["tiny"].update(d_model=32, heads=2, encoder_layers=1, decoder_layers=1,
                       text_encoder="hashed")
    tiny_conf.write_text(yaml.safe_dump(cfg, sort_keys=False))
    # TriCL at test sizes too: every `dvc exp run` below reruns it (cluster is upstream)
    tricl_conf = dest / "conf/tricl/default.yaml"
    tricl = yaml.safe_load(tricl_conf.read_text())
    tricl.update(epochs=2, hidden_dim=32, proj_dim=32)
    tricl["probe"].update(C=[0.1], folds=2, max_iter=100)
    tricl_conf.write_text(yaml.safe_dump(tricl, sort_keys=False, allow_unicode=True))
    planner_conf = dest / "conf/planner/default.yaml"
    planner = yaml.safe_load(planner_conf.read_text())
    planner.update(num_candidates=2, max_new_tokens=128)
    planner_conf.write_text(yaml.safe_dump(planner, sort_keys=False))
    stages = yaml.safe_load((dest / "dvc.yaml").read_text())["stages"]
    outs = [o if isinstance(o, str) else next(iter(o)) for st in stages.values()
            for o in st.get("outs", [])]
    if not any(o in ("data/tricl", "data/tricl/knowledge.parquet") for o in outs):
        from gala_core.data import schema
        from gala_core.data.io import write_table

        write_table([], dest / "data/tricl/knowledge.parquet", schema.KNOWLEDGE)
    run([sys.executable, "-m", "gala_core.params"], dest, env)
    run(["git", "add", "-A", "conf", "params.yaml"], dest, env)
    run(["git", "commit", "-qm", "test sizes for the planner"], dest, env)


@pytest.fixture(scope="module")
def repo(tmp_path_factory, actplan_root):
    """A copy of the project's tracked files as a fresh git + DVC repo."""
    dest = tmp_path_factory.mktemp("e2e") / "project"
    env = make_scratch_project(dest, actplan_root)
    assert yaml.safe_load((dest / "params.yaml").read_text())["dataset"]["root"] == str(actplan_root)
    _tiny_planner_sizes(dest, env)
    return dest, env


def _dvc(repo, *args, check=True):
    dest, env = repo
    return _run([sys.executable, "-m", "dvc", *args], dest, env, check=check)


def test_repro_builds_every_artifact(repo):
    dest, _ = repo
    out = _dvc(repo, "repro").stdout
    assert "[prepare] 321 instances (train 240, val 81; counterfactual 98, normal 223)" in out
    samples = pl.read_parquet(dest / "data/samples.parquet")
    assert samples.height == 321
    objects = pl.read_parquet(dest / "data/objects.parquet")
    assert objects.height > 3000 and objects["sample_id"].n_unique() == 318
    edges = pl.read_parquet(dest / "data/hyperedges.parquet")
    incidence = pl.read_parquet(dest / "data/incidence.parquet")
    # every object is covered by exactly one hyperedge (noise -> singletons by default)
    assert incidence.height == objects.height
    assert edges["size"].sum() == objects.height
    metrics = _dvc(repo, "metrics", "show", "--json").stdout
    assert "instances" in metrics and "hyperedges" in metrics and "gpt4v" in metrics
    table = (dest / "data/eval/table1.md").read_text()
    assert "| GPT-4V (shipped) |" in table and "Counterfactual Corr" in table
    assert "Counterfactual Goal" in table
    # fit-judge reran from scratch on the train split: the committed judge is what it makes
    import json

    judge = "gala_core/resources/corr_judge.json"
    assert "Running stage 'fit-judge'" in out
    refit, committed = (json.loads((root / judge).read_text()) for root in (dest, REPO_ROOT))
    assert refit["features"] == committed["features"]
    assert refit["threshold"] == committed["threshold"]
    for key in ("coef", "mean", "scale"):  # a BLAS may differ in the last digit
        assert refit[key] == pytest.approx(committed[key], abs=1e-5), key


def test_planner_stages_write_records_predictions_and_metrics(repo):
    dest, _ = repo
    sft = pl.read_parquet(dest / "data/sft/train.parquet")
    assert sft.height == 240 and (sft["prompt"].str.contains("Write the plan")).all()
    meta = json.loads((dest / "data/sft/internvl/meta.json").read_text())
    assert set(meta) == {"actplan1k_train", "actplan1k_val"}
    first = json.loads((dest / "data/sft/internvl/val.jsonl").read_text().splitlines()[0])
    assert [c["from"] for c in first["conversations"]] == ["human", "gpt"]
    assert (dest / "data/finetune/model/model.safetensors").exists()
    preds = pl.read_parquet(dest / "data/predictions/val.parquet")
    rows = preds.group_by("planner", "decoding").len().sort("planner", "decoding").rows()
    assert rows == [("retrieval", "nearest_task", 81), ("tiny", "greedy", 81),
                    ("tiny", "verified", 81)]
    shown = _dvc(repo, "metrics", "show", "--json").stdout
    assert "data/eval/planner.json" in shown and '"planner_verified"' in shown
    planner = json.loads((dest / "data/eval/planner.json").read_text())
    assert set(planner) == {"planner", "planner_verified", "retrieval"}
    assert set(planner["retrieval"]["val"]) >= {"all", "normal", "counterfactual"}
    assert planner["planner"]["val"]["all"]["n"] == 81  # every val instance is scored
    table = (dest / "data/eval/table1.md").read_text()
    assert "Planner (tiny, greedy)" in table and "Retrieval baseline" in table


def test_second_repro_is_a_noop_and_deterministic(repo):
    dest, _ = repo
    before = {p: (dest / p).read_bytes() for p in ("data/samples.parquet",
                                                   "data/objects.parquet",
                                                   "data/hyperedges.parquet",
                                                   "data/eval/metrics.json",
                                                   "data/eval/samples/gpt4v.parquet",
                                                   "data/finetune/model/model.safetensors",
                                                   "data/predictions/val.parquet",
                                                   "data/eval/planner.json")}
    out = _dvc(repo, "repro").stdout
    assert "Running stage" not in out
    assert "up to date" in _dvc(repo, "status").stdout
    _dvc(repo, "repro", "--force", "prepare", "detect", "cluster", "sft-build", "finetune",
         "predict", "evaluate", "--single-item")
    for path, data in before.items():
        assert (dest / path).read_bytes() == data, f"{path} changed on a forced rerun"


def test_editing_a_cluster_param_reruns_only_cluster(repo):
    dest, _ = repo
    params_path = dest / "params.yaml"
    original = params_path.read_text()
    params = yaml.safe_load(original)
    params["cluster"]["eps"] = 2.5
    params_path.write_text(yaml.safe_dump(params, sort_keys=False))
    try:
        status = _dvc(repo, "status").stdout
        assert "cluster:" in status
        assert "prepare:" not in status and "detect:" not in status
        assert "evaluate:" not in status
    finally:
        params_path.write_text(original)
    assert "up to date" in _dvc(repo, "status").stdout


def test_hydra_composition_through_dvc_exp_run(repo):
    dest, _ = repo
    out = _dvc(repo, "exp", "run", "-S", "cluster.eps=3.0", "-S", "cluster.noise=nearest").stdout
    assert "Running stage 'cluster'" in out
    assert "Running stage 'prepare'" not in out and "Running stage 'detect'" not in out
    composed = yaml.safe_load((dest / "params.yaml").read_text())
    assert composed["cluster"] == {"eps": 3.0, "min_samples": 2, "noise": "nearest"}
    assert composed["detect"]["backend"] == "scene_graph"
    edges = pl.read_parquet(dest / "data/hyperedges.parquet")
    assert not edges["is_noise"].any()


def test_dvc_exp_run_switches_detect_backend_to_ultralytics(repo):
    dest, _ = repo
    out = _dvc(repo, "exp", "run", "-S", "detect=ultralytics", "-S", "detect.weights=yolov8n.yaml",
               "-S", "detect.conf=0.0", "-S", "detect.imgsz=64", "-S",
               "detect.filter_to_classes=false").stdout
    assert "Running stage 'detect'" in out and "Running stage 'prepare'" not in out
    assert yaml.safe_load((dest / "params.yaml").read_text())["detect"]["backend"] == "ultralytics"
    objects = pl.read_parquet(dest / "data/objects.parquet")
    assert set(objects["backend"]) == {"ultralytics"}
    # Only the annotated pair ships frames; every other sample is reported, not dropped.
    assert objects["sample_id"].n_unique() == 2
    report = pl.read_parquet(dest / "data/detect_report.parquet")
    assert report.height == 321
    assert report.filter(pl.col("n_objects") == 0)["problems"].list.len().min() >= 1


def test_editing_an_area_label_param_reruns_only_area_label(repo):
    dest, _ = repo
    params_path = dest / "params.yaml"
    original = params_path.read_text()
    params = yaml.safe_load(original)
    params["area_label"]["prior_weight"] = 0.5
    params_path.write_text(yaml.safe_dump(params, sort_keys=False))
    try:
        status = _dvc(repo, "status").stdout
        assert "area-label:" in status
        for earlier in ("prepare:", "detect:", "cluster:", "counterfactual-score:", "evaluate:"):
            assert earlier not in status, status
    finally:
        params_path.write_text(original)
    assert "up to date" in _dvc(repo, "status").stdout
