"""End to end on generated data: `dvc repro` (the default, benchmark=[demo]) in a fresh git repo.

The session's shared project (``demo_template``: the repository's DAG at test sizes, reproduced
once) generated its own households (demo-data), read them (prepare), built and drew the
hypergraphs and scored the gold plans: every gold plan must score Exec = 1 and Corr = 1 through
the real evaluate stage, normal and counterfactual. The tests that rerun stages use a copy.
"""

from __future__ import annotations

import json
import sys

import polars as pl
import pytest
import yaml

from gala_core.scratch import run
from tests.support.scratch import DEMO_N as N


@pytest.fixture(scope="module")
def repo(demo_project):
    return demo_project


def _dvc(repo, *args):
    dest, env = repo
    return run([sys.executable, "-m", "dvc", *args], dest, env).stdout


def test_repro_on_generated_data_scores_every_gold_plan_perfectly(demo_template):
    dest, env, out = demo_template
    repo = dest, env
    params = yaml.safe_load((dest / "params.yaml").read_text())
    assert list(params["benchmarks"]) == ["demo"] and params["human_labels"] == {}
    assert params["generated"] == {"demo": {}}
    assert params["benchmarks"]["demo"]["root"] == "data/households"
    assert f"[demo-data] wrote {N} instances" in out
    assert f"[prepare] {N} instances" in out and "no problems" in out
    samples = pl.read_parquet(dest / "data/demo/samples.parquet")
    assert samples.height == N and samples["bddl_ok"].all()
    assert samples["frames"].list.len().min() == 1
    metrics = json.loads((dest / "data/demo/eval/metrics.json").read_text())
    for source in ("gold", "gold_2"):
        for variant in ("normal", "counterfactual"):
            m = metrics[source][variant]
            assert m["n"] == N // 2 and m["exec"] == 1.0 and m["corr"] == 1.0, (source, m)
            # every gold plan reaches its BDDL goal (the strict check), not only the judge's
            assert m["goal"] == 1.0, (source, m)
    rows = pl.read_parquet(dest / "data/demo/eval/samples/gold.parquet")
    assert rows.height == N and rows["excluded"].is_null().all()
    assert (rows["exec"] == 1.0).all() and (rows["goal"] == 1.0).all()
    assert (rows["n_steps"] > 0).all() and (rows["first_failure_step"].is_null()).all()
    assert len(list((dest / "data/demo/render").glob("[0-9]*.png"))) == 2  # render.max_samples
    assert (dest / "data/demo/render/index.html").is_file()
    # the report joins the enabled benchmarks: here the generated households alone
    table = json.loads((dest / "data/report/table1.json").read_text())
    assert set(table["benchmarks"]) == {"demo"}
    gold = [c for c in table["cells"] if c["method"] == "gold" and c["variant"] == "normal"]
    assert gold and all(c["exec"] == 1.0 and c["goal"] == 1.0 for c in gold)
    assert "Generated households Normal Exec" in (dest / "data/report/table1.md").read_text()
    shown = json.loads(_dvc(repo, "metrics", "show", "--json"))
    shown_files = {f for rev in shown.values() for f in rev["data"]}
    assert shown_files == {"data/demo/metrics/headline.json"}  # the resources stay out of it
    stages = ("prepare", "detect", "cluster", "area-label", "counterfactual-score", "render",
              "tricl-encode", "sft-build", "finetune", "predict", "evaluate")
    recorded = {p.relative_to(dest).as_posix() for p in (dest / "data").rglob("resources/*.json")}
    assert recorded == {"data/metrics/resources/demo-data.json",
                        "data/metrics/resources/report.json",
                        *(f"data/demo/metrics/resources/{s}.json" for s in stages)}
    used = json.loads((dest / "data/demo/metrics/resources/tricl-encode.json").read_text())
    assert used["stage"] == "tricl-encode" and used["wall_s"] > 0 and used["peak_rss_mb"] > 100


def test_second_repro_is_a_noop_and_forced_rerun_is_byte_identical(repo):
    dest, _ = repo
    paths = ["data/demo/samples.parquet", "data/demo/objects.parquet", "data/demo/hyperedges.parquet",
             "data/demo/eval/metrics.json"]
    pngs = sorted((dest / "data/demo/render").glob("*.png"))
    before = {p: (dest / p).read_bytes() for p in paths}
    before_demo = {p.relative_to(dest): p.read_bytes() for p in (dest / "data/households").rglob("*")
                   if p.is_file()}
    before_png = {p.name: p.read_bytes() for p in pngs}
    assert "Running stage" not in _dvc(repo, "repro")
    _dvc(repo, "repro", "--force", "demo-data@demo", "prepare@demo", "render@demo", "--single-item")
    for p, data in before.items():
        assert (dest / p).read_bytes() == data, p
    assert {p.relative_to(dest): p.read_bytes() for p in (dest / "data/households").rglob("*")
            if p.is_file()} == before_demo
    assert {p.name: p.read_bytes() for p in (dest / "data/demo/render").glob("*.png")} == before_png


def test_render_param_reruns_only_render(repo):
    dest, _ = repo
    out = _dvc(repo, "exp", "run", "-S", f"demo_data.n={N}", "-S", "render.max_samples=3")
    assert "Running stage 'render@demo'" in out
    assert "Running stage 'demo-data@demo'" not in out
    assert "Running stage 'prepare@demo'" not in out
    assert len(list((dest / "data/demo/render").glob("[0-9]*.png"))) == 3
