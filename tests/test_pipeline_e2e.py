"""End to end on the real data: both benchmarks in one DAG, in a temporary git repo.

The copy keeps the repository's default (the generated households) and turns on ActPlan-1K
and ALFRED with the README's command, `dvc exp run -S 'benchmark=[actplan1k,alfred]'`; then
caching, per-benchmark param tracking and Hydra composition. ActPlan-1K runs whole (fit-judge
must reproduce the committed judge); ALFRED runs the first instances of each split, and TriCL
and the planner run at test sizes. The `dvc exp run`s after the first name the stages they
check as targets, so they rerun those (not the whole DAG below them); the tests that read
`dvc status` come before them.
"""

from __future__ import annotations

import json
import subprocess
import sys

import polars as pl
import pytest
import yaml

from gala_core.scratch import make_scratch_project, run
from tests.support.paths import REPO_ROOT
from tests.support.scratch import use_test_sizes

BOTH = "benchmark=[actplan1k,alfred]"
ALFRED_PER_SPLIT = 12


def _run(args, cwd, env, check=True):
    if check:
        return run(args, cwd, env)
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)


def _test_sizes(dest, env):
    """Test sizes (scratch_project.use_test_sizes) and the first ALFRED instances of each
    split, set in conf/ so that every `dvc exp run` (which recomposes conf/) keeps them."""
    use_test_sizes(dest)
    alfred = dest / "conf/benchmark/alfred.yaml"
    alfred.write_text(alfred.read_text().replace("max_per_split: 0 ",
                                                 f"max_per_split: {ALFRED_PER_SPLIT} "))
    run([sys.executable, "-m", "gala_core.params"], dest, env)
    run(["git", "add", "-A", "conf", "params.yaml"], dest, env)
    run(["git", "commit", "-qm", "test sizes"], dest, env)


@pytest.fixture(scope="module")
def e2e_project(tmp_path_factory, actplan_root, alfred_root):
    """A copy of the project's tracked files as a fresh git + DVC repo, both benchmarks on."""
    dest = tmp_path_factory.mktemp("e2e") / "project"
    env = make_scratch_project(dest, {"actplan1k": actplan_root, "alfred": alfred_root},
                               default=False)
    _test_sizes(dest, env)
    out = _run([sys.executable, "-m", "dvc", "exp", "run", "-S", BOTH], dest, env).stdout
    return dest, env, out


@pytest.fixture(scope="module")
def repo(e2e_project):
    return e2e_project


def _dvc(repo, *args, check=True):
    dest, env, _ = repo
    return _run([sys.executable, "-m", "dvc", *args], dest, env, check=check)


def test_readme_command_runs_both_benchmarks_into_table1(repo):
    dest, _, out = repo
    params = yaml.safe_load((dest / "params.yaml").read_text())
    assert list(params["benchmarks"]) == ["actplan1k", "alfred"]
    assert "[prepare] 321 instances (train 240, val 81; counterfactual 98, normal 223)" in out
    for stage in ("evaluate@actplan1k", "evaluate@alfred", "fit-judge@actplan1k", "report"):
        assert f"Running stage '{stage}'" in out, stage
    # the generated households are not enabled: neither generated nor read
    assert "Running stage 'prepare@demo'" not in out and "demo-data" not in out
    samples = pl.read_parquet(dest / "data/actplan1k/samples.parquet")
    assert samples.height == 321
    objects = pl.read_parquet(dest / "data/actplan1k/objects.parquet")
    assert objects.height > 3000 and objects["sample_id"].n_unique() == 318
    incidence = pl.read_parquet(dest / "data/actplan1k/incidence.parquet")
    assert incidence.height == objects.height  # noise -> singletons: every object covered
    alfred = pl.read_parquet(dest / "data/alfred/samples.parquet")
    assert alfred.group_by("split").len().sort("split").rows() == [
        ("train", ALFRED_PER_SPLIT), ("val", ALFRED_PER_SPLIT)]
    table = json.loads((dest / "data/report/table1.json").read_text())
    assert set(table["benchmarks"]) == {"actplan1k", "alfred"}
    cells = table["cells"]

    def cell(benchmark, method, decoding, variant, split="val"):
        found = [c for c in cells if (c["benchmark"], c["method"], c["decoding"], c["variant"],
                                      c["split"]) == (benchmark, method, decoding, variant, split)]
        assert len(found) == 1, (benchmark, method, decoding, variant, split)
        return found[0]

    for variant in ("normal", "counterfactual"):
        for method, decoding in (("retrieval", None), ("tiny", "greedy"), ("tiny", "verified")):
            assert cell("actplan1k", method, decoding, variant)["n"] > 0
    for method, decoding in (("retrieval", None), ("tiny", "greedy"), ("tiny", "verified")):
        c = cell("alfred", method, decoding, "all")
        assert c["n"] == ALFRED_PER_SPLIT and 0.0 <= c["corr"] <= 1.0 and c["goal"] == c["corr"]
    # ALFRED's gold plans reach their task type's goal (the executor is not lenient: a random
    # plan scores near 0; measured 99 % on the whole splits)
    assert cell("alfred", "gold", None, "all")["corr"] >= 0.9
    markdown = (dest / "data/report/table1.md").read_text()
    assert "ActPlan-1K Counterfactual Corr" in markdown and "ALFRED Corr" in markdown
    assert "GaLa (quoted from the paper, test split)" in markdown
    # fit-judge reran from scratch on the ActPlan-1K train split: it makes the committed judge
    judge = "gala_core/resources/corr_judge.json"
    refit, committed = (json.loads((root / judge).read_text()) for root in (dest, REPO_ROOT))
    assert refit["features"] == committed["features"]
    assert refit["threshold"] == committed["threshold"]
    for key in ("coef", "mean", "scale", "intercept"):  # a BLAS may differ in the last digit
        assert refit[key] == pytest.approx(committed[key], abs=1e-5), key
    # the one check of the committed judge against a refit (CI runs this DAG anyway): its fit
    # record too, out-of-fold (activity-grouped) MCC well above chance
    assert refit["meta"]["fit_split"] == committed["meta"]["fit_split"] == "train"
    for key in ("n_labelled", "n_negatives", "oof_mcc"):
        assert refit["meta"]["fit"][key] == committed["meta"]["fit"][key], key
    assert committed["meta"]["fit"]["oof_mcc"] > 0.3
    assert committed["meta"]["fit"]["n_negatives"] > 1000


def test_metrics_show_prints_the_headline_only(repo):
    shown = json.loads(_dvc(repo, "metrics", "show", "--json").stdout)
    files = {f for rev in shown.values() for f in rev["data"]}
    assert files == {"data/actplan1k/metrics/headline.json", "data/alfred/metrics/headline.json"}
    for rev in shown.values():
        for data in rev["data"].values():
            flat = json.dumps(data["data"])
            assert '"tiny_greedy"' in flat and '"retrieval"' in flat


def test_planner_stages_write_records_predictions_and_metrics(repo):
    dest, _, _ = repo
    sft = pl.read_parquet(dest / "data/actplan1k/sft/train.parquet")
    assert sft.height == 240 and (sft["prompt"].str.contains("Write the plan")).all()
    meta = json.loads((dest / "data/actplan1k/sft/internvl/meta.json").read_text())
    assert set(meta) == {"actplan1k_train", "actplan1k_val"}
    assert (dest / "data/actplan1k/finetune/model/model.safetensors").exists()
    preds = pl.read_parquet(dest / "data/actplan1k/predictions/val.parquet")
    rows = preds.group_by("planner", "decoding").len().sort("planner", "decoding").rows()
    assert rows == [("retrieval", "nearest_task", 81), ("tiny", "greedy", 81),
                    ("tiny", "verified", 81)]
    planner = json.loads((dest / "data/actplan1k/eval/planner.json").read_text())
    assert set(planner) == {"planner", "planner_verified", "retrieval"}
    assert planner["planner"]["val"]["all"]["n"] == 81  # every val instance is scored
    alfred = pl.read_parquet(dest / "data/alfred/predictions/val.parquet")
    assert alfred.height == 3 * ALFRED_PER_SPLIT


def test_second_repro_is_a_noop_and_deterministic(repo):
    dest, _, _ = repo
    before = {p: (dest / p).read_bytes() for p in (
        "data/actplan1k/samples.parquet", "data/actplan1k/objects.parquet",
        "data/actplan1k/hyperedges.parquet", "data/actplan1k/eval/metrics.json",
        "data/actplan1k/eval/samples/gpt4v.parquet",
        "data/actplan1k/finetune/model/model.safetensors",
        "data/actplan1k/predictions/val.parquet", "data/alfred/predictions/val.parquet",
        "data/report/table1.json")}
    out = _dvc(repo, "repro").stdout
    assert "Running stage" not in out
    assert "up to date" in _dvc(repo, "status").stdout
    _dvc(repo, "repro", "--force", "--single-item", "prepare@actplan1k", "detect@actplan1k",
         "cluster@actplan1k", "sft-build@actplan1k", "finetune@actplan1k", "predict@actplan1k",
         "evaluate@actplan1k", "predict@alfred", "report")
    for path, data in before.items():
        assert (dest / path).read_bytes() == data, f"{path} changed on a forced rerun"


def test_a_benchmarks_own_param_reruns_only_its_stages(repo):
    dest, _, _ = repo
    params_path = dest / "params.yaml"
    original = params_path.read_text()
    params = yaml.safe_load(original)
    params["benchmarks"]["alfred"]["cluster_eps"] = 0.75
    params_path.write_text(yaml.safe_dump(params, sort_keys=False))
    try:
        status = _dvc(repo, "status").stdout
        assert "cluster@alfred:" in status
        for other in ("cluster@actplan1k:", "prepare@alfred:", "detect@alfred:"):
            assert other not in status, status
    finally:
        params_path.write_text(original)
    assert "up to date" in _dvc(repo, "status").stdout


def test_editing_an_area_label_param_reruns_only_area_label(repo):
    dest, _, _ = repo
    params_path = dest / "params.yaml"
    original = params_path.read_text()
    params = yaml.safe_load(original)
    params["area_label"]["prior_weight"] = 0.5
    params_path.write_text(yaml.safe_dump(params, sort_keys=False))
    try:
        status = _dvc(repo, "status").stdout
        assert "area-label@actplan1k:" in status
        for earlier in ("prepare@", "detect@", "cluster@", "counterfactual-score@",
                        "evaluate@"):
            assert earlier not in status, status
    finally:
        params_path.write_text(original)
    assert "up to date" in _dvc(repo, "status").stdout


def test_hydra_composition_through_dvc_exp_run(repo):
    dest, _, _ = repo
    # a shared key (cluster.noise) and one benchmark's own (its DBSCAN eps), in one exp run
    # the targets: Hydra composes conf/ whatever the targets, and only the stages the check
    # reads (and whatever upstream of them changed) rerun
    out = _dvc(repo, "exp", "run", "-S", BOTH, "-S", "cluster.noise=nearest",
               "-S", "benchmarks.actplan1k.cluster_eps=3.0", "cluster@actplan1k",
               "cluster@alfred").stdout
    assert "Running stage 'cluster@actplan1k'" in out and "Running stage 'cluster@alfred'" in out
    assert "Running stage 'prepare@actplan1k'" not in out
    assert "Running stage 'detect@alfred'" not in out
    composed = yaml.safe_load((dest / "params.yaml").read_text())
    assert composed["cluster"] == {"min_samples": 2, "noise": "nearest"}
    assert composed["benchmarks"]["actplan1k"]["cluster_eps"] == 3.0
    assert composed["benchmarks"]["alfred"]["cluster_eps"] == 0.5
    # nearest: every noise point joins its nearest hyperedge (at eps 3 every scene has one)
    assert composed["detect"]["backend"] == "scene_graph"
    edges = pl.read_parquet(dest / "data/actplan1k/hyperedges.parquet")
    assert not edges["is_noise"].any()


def test_dvc_exp_run_switches_detect_backend_to_ultralytics(repo):
    dest, _, _ = repo
    # ActPlan-1K alone: the trimmed ALFRED copy ships no frames to detect on
    out = _dvc(repo, "exp", "run", "-S", "benchmark=[actplan1k]", "-S", "detect=ultralytics",
               "-S", "detect.weights=yolov8n.yaml", "-S", "detect.conf=0.0",
               "-S", "detect.imgsz=64", "-S", "detect.filter_to_classes=false",
               "detect@actplan1k").stdout
    assert "Running stage 'detect@actplan1k'" in out
    assert "Running stage 'prepare@actplan1k'" not in out
    composed = yaml.safe_load((dest / "params.yaml").read_text())
    assert composed["detect"]["backend"] == "ultralytics"
    objects = pl.read_parquet(dest / "data/actplan1k/objects.parquet")
    assert set(objects["backend"]) == {"ultralytics"}
    # Only the annotated pair ships frames; every other sample is reported, not dropped.
    assert objects["sample_id"].n_unique() == 2
    report = pl.read_parquet(dest / "data/actplan1k/detect_report.parquet")
    assert report.height == 321
    assert report.filter(pl.col("n_objects") == 0)["problems"].list.len().min() >= 1
