"""The benchmark registry, the per-benchmark params view and Table 1 in the paper's layout."""

from __future__ import annotations

import json

import pytest

from gala_core.benchmarks import registry
from gala_core.config import select_benchmark
from gala_core.errors import ConfigError, GalaError
from gala_core.evaluation.table1 import benchmark_part, headline, joint_table
from gala_core.pipeline.prepare import first_per_split
from gala_core.pipeline.report import report


def test_registry_dispatches_by_name_and_names_the_known_ones():
    assert registry.get("alfred").score_sample is not None
    assert registry.get("alfred").corr == "goal" and not registry.get("alfred").variants
    assert registry.get("actplan1k").score_sample is None  # the shared BDDL simulator
    with pytest.raises(ConfigError, match="unknown benchmark 'alfred2'; known: actplan1k"):
        registry.get("alfred2")


def test_registry_recognises_layouts(tmp_path, alfred_root):
    assert registry.detect_dataset(alfred_root) == "alfred"
    (tmp_path / "manifest.json").write_text("{}")
    assert registry.detect_dataset(tmp_path) == "demo"
    assert registry.detect_dataset(tmp_path / "nothing") == "actplan1k"


def test_select_benchmark_gives_the_stage_its_benchmark_and_refuses_a_disabled_one():
    params = {"benchmarks": {"demo": {"root": "data/households", "cluster_eps": 1.0}}}
    assert select_benchmark(params, "demo")["dataset"] == {
        "name": "demo", "root": "data/households", "cluster_eps": 1.0}
    with pytest.raises(ConfigError, match="benchmark 'alfred' is not enabled .*enabled: demo"):
        select_benchmark(params, "alfred")


def test_first_per_split_is_a_deterministic_prefix():
    rows = [{"sample_id": f"{s}{i}", "split": s} for s in ("val", "train") for i in (3, 1, 2)]
    kept = first_per_split(rows, 2)
    assert [r["sample_id"] for r in kept] == ["train1", "train2", "val1", "val2"]


def _block(exec_, lcs, corr, goal, n):
    cell = {"exec": exec_, "lcs": lcs, "corr": corr, "goal": goal, "n": n, "n_lcs": n}
    return {"all": cell, "normal": dict(cell), "counterfactual": {**cell, "n": 0}}


def _parts():
    actplan = benchmark_part(
        "actplan1k", "ActPlan-1K", "judge", True,
        {"gpt4v": {**_block(0.5, 0.4, 0.25, 0.1, 4), "splits": {
            "val": _block(0.5, 0.4, 0.25, 0.1, 4), "test": _block(0.6, 0.5, 0.3, 0.2, 2)}}},
        {"planner": {"val": _block(0.8, 0.6, 0.5, 0.4, 4)}}, "tiny")
    alfred = benchmark_part(
        "alfred", "ALFRED", "goal", False, {},
        {"retrieval": {"val": _block(0.934, 0.674, 0.603, 0.603, 10)},
         "planner_verified": {"val": _block(0.95, 0.7, 0.8, 0.8, 10)}}, "tiny")
    return actplan, alfred


def test_table1_cells_markdown_and_paper_rows():
    actplan, alfred = _parts()
    markdown, data = joint_table([actplan, alfred])
    cells = {(c["benchmark"], c["split"], c["method"], c["decoding"], c["variant"]): c
             for c in data["cells"]}
    assert cells[("alfred", "val", "tiny", "verified", "all")]["corr"] == 0.8
    assert cells[("actplan1k", "test", "gpt4v", None, "normal")]["exec"] == 0.6
    # a variant with no scored instance is no cell (Table 1 leaves out rows with no data)
    assert ("actplan1k", "val", "gpt4v", None, "counterfactual") not in cells
    val = markdown.split("### Table 1, test split")[0]
    header = next(line for line in val.splitlines() if line.startswith("| Method"))
    # Goal beside Corr where Corr is the judge; ALFRED's Corr is its goal, so no Goal column
    assert "ActPlan-1K Normal Goal" in header and "ALFRED Goal" not in header
    row = next(line for line in val.splitlines() if line.startswith("| Planner (tiny, best of"))
    values = dict(zip([h.strip() for h in header.strip("|").split("|")],
                      [v.strip() for v in row.strip("|").split("|")]))
    assert (values["ALFRED LCS"], values["ALFRED Corr"], values["ALFRED n"]) == (
        "0.700", "80.0", "10")  # LCS in [0, 1], Corr in %
    gala = next(line for line in val.splitlines() if line.startswith("| GaLa (quoted"))
    assert "55.1" in gala and "0.59" in gala and "89.9" in gala and "50.1" in gala
    assert {p["method"] for p in data["paper"]} == {"GaLa", "LLaPa", "InternVL3-8B", "GPT-4o"}


def test_headline_is_the_planner_and_retrieval_rows_on_val():
    _, alfred = _parts()
    h = headline(alfred, {"judge_val": {"mcc": 0.5}})
    assert h == {"val": {"retrieval": {"exec": 0.934, "lcs": 0.674, "corr": 0.603},
                         "tiny_verified": {"exec": 0.95, "lcs": 0.7, "corr": 0.8}},
                 "judge_val": {"mcc": 0.5}}


def test_report_joins_enabled_benchmarks_only(tmp_path):
    actplan, alfred = _parts()
    parts = tmp_path / "parts"
    parts.mkdir()
    for p in (actplan, alfred):
        (parts / f"{p['benchmark']}.json").write_text(json.dumps(p))
    data = report({"benchmarks": {"alfred": {}}}, parts, tmp_path / "out")
    assert set(data["benchmarks"]) == {"alfred"}  # actplan1k's part is stale: not enabled
    assert "ActPlan-1K" not in (tmp_path / "out/table1.md").read_text()
    with pytest.raises(GalaError, match="run `dvc repro evaluate@demo`"):
        report({"benchmarks": {"demo": {}}}, parts, tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


def test_a_benchmark_overrides_shared_settings_and_a_misspelled_override_is_an_error():
    params = {"tricl": {"epochs": 100, "lr": 0.1, "probe": {"C": [1.0], "folds": 5}},
              "benchmarks": {"alfred": {"tricl": {"epochs": 2, "probe": {"folds": 2}}},
                             "demo": {"tricl": {"epoch": 2}}}}
    alfred = select_benchmark(params, "alfred")
    assert alfred["tricl"] == {"epochs": 2, "lr": 0.1, "probe": {"C": [1.0], "folds": 2}}
    assert params["tricl"]["epochs"] == 100  # the shared section itself is untouched
    with pytest.raises(ConfigError, match="unknown parameter 'benchmarks.demo.tricl.epoch'"):
        select_benchmark(params, "demo")
