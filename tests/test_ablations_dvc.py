"""Table 2 end to end on generated households: `gala ablations run` as DVC queued experiments.

A copy of the session's reproduced project at test sizes (24 instances; 2-epoch TriCL, 1-epoch
tiny planner) runs one row of each kind with seed 0 (GaLa; w/o Hyper, which changes the prompt;
w/o L_m, a loss row, which retrains TriCL; the untrained control; GaLa (joint), which changes
training only; the command reproduces the workspace first, here a no-op: GaLa, seed 0), then
resumes the grid with a second seed for GaLa and w/o Hyper: the table must have every row run,
pool the seeds, agree with each experiment's own headline metric, and GaLa's seed 0 must give
the workspace's predictions byte for byte. The other two loss rows differ from w/o L_m only in
their ``tricl.losses`` (tests/test_ablations.py checks every row's overrides); leaving them out
keeps two DVC experiments out of CI's critical path.
"""


from __future__ import annotations

import json
import sys

import polars as pl
import pytest
import yaml

from gala_core.scratch import run
from tests.support.paths import REPO_ROOT

#: the rows the grid runs here, in Table 2's order
RUN = ("gala", "no_hyper", "no_lm", "untrained", "joint")


@pytest.fixture(scope="module")
def repo(demo_project):
    """The grid on a copy of the session's reproduced project (its base is up to date)."""
    dest, env = demo_project
    gala = [sys.executable, "-m", "gala_core.cli", "ablations", "run", "--n-boot", "500"]
    first = run([*gala, "--rows", *RUN, "--seeds", "0"], dest, env).stdout
    second = run([*gala, "--rows", "gala", "no_hyper", "--seeds", "0", "1"], dest, env).stdout
    table = json.loads((dest / "data/report/table2.json").read_text())
    return dest, env, first, second, table


def test_the_grid_resumes_and_the_table_has_every_row_with_pooled_seeds(repo):
    dest, _, first, second, table = repo
    # the workspace was reproduced with these params: the grid's base reruns nothing
    assert "params.yaml recomposed" not in first and "Running stage" not in first.split(
        "queued")[0]
    assert f"{len(RUN)} cells, {len(RUN)} queued (0 already run)" in first
    assert "4 cells, 2 queued (2 already run)" in second
    samples = pl.read_parquet(dest / "data/demo/samples.parquet")
    n_val = samples.filter(pl.col("split") == "val").height
    assert n_val > 0
    demo = table["benchmarks"]["demo"]
    assert demo["variants"] == ["counterfactual", "normal"]
    for decoding in ("greedy", "verified"):
        rows = {r["row"]: r for r in demo[decoding]}
        assert tuple(rows) == RUN
        assert rows["gala"]["seeds"] == [0, 1] and rows["no_lm"]["seeds"] == [0]
        counts = [rows["gala"]["cells"][v]["exec"]["n"] for v in demo["variants"]]
        assert sum(counts) == n_val and min(counts) > 0
        pooled = rows["no_hyper"]["cells"]["normal"]["corr"]["vs_gala"]
        assert pooled["seeds"] == [0, 1] and pooled["low"] <= pooled["diff"] <= pooled["high"]
        single = rows["no_lm"]["cells"]["counterfactual"]["lcs"]["vs_gala"]
        assert single["seeds"] == [0]
        # the difference is the difference of the two rows' means on the seeds they share
        means = [rows[k]["cells"]["counterfactual"]["lcs"]["per_seed"][0]
                 for k in ("no_lm", "gala")]
        assert single["diff"] == pytest.approx(means[0] - means[1], abs=2e-3)
    md = (dest / "data/report/table2.md").read_text()
    assert "| w/o L_m | 1 |" in md and "| GaLa | 2 |" in md and "Room probe on val" in md
    diffs = pl.read_csv(dest / "data/report/table2_diffs.csv")
    # rows vs GaLa x variants x metrics x decodings
    assert diffs.height == (len(RUN) - 1) * 2 * 3 * 2
    assert (dest / "data/report/table2.png").stat().st_size > 0


def test_the_table_agrees_with_each_experiments_own_headline_metric(repo):
    dest, env, _, _, table = repo
    shown = json.loads(run([sys.executable, "-m", "dvc", "exp", "show", "--json"], dest,
                           env).stdout)
    headline = {}
    for baseline in shown:
        for exp in baseline.get("experiments") or []:
            rev = exp["revs"][0]
            headline[rev["name"]] = rev["data"]["metrics"][
                "data/demo/metrics/headline.json"]["data"]["val"]["tiny_greedy"]
    rows = {r["row"]: r for r in table["benchmarks"]["demo"]["greedy"]}
    for key, row in rows.items():
        for seed, name in zip(row["seeds"], row["experiments"]):
            assert name == f"abl-{key}-s{seed}"
            cells = row["cells"]
            i = row["seeds"].index(seed)
            n = [cells[v]["exec"]["n"] for v in ("counterfactual", "normal")]
            pooled = sum(cells[v]["exec"]["per_seed"][i] * k
                         for v, k in zip(("counterfactual", "normal"), n)) / sum(n)
            assert pooled == pytest.approx(100 * headline[name]["exec"], abs=0.05), name


def test_same_seed_same_predictions_and_an_ablation_reruns_only_what_it_touches(repo):
    dest, env, _, _, table = repo
    lock = yaml.safe_load((dest / "dvc.lock").read_text())
    workspace = next(o["md5"] for o in lock["stages"]["predict@demo"]["outs"]
                     if o["path"] == "data/demo/predictions")
    assert table["predictions_md5"]["abl-gala-s0"]["demo"] == workspace
    # GaLa at seed 0 is the workspace's own setting: every stage is up to date in its copy
    gala = run([sys.executable, "-m", "dvc", "queue", "logs", "abl-gala-s0"], dest, env).stdout
    assert "Running stage" not in gala and "Stage 'finetune@demo' didn't change" in gala
    log = run([sys.executable, "-m", "dvc", "queue", "logs", "abl-no_lm-s0"], dest, env).stdout
    for stage in ("prepare", "detect", "cluster", "area-label", "counterfactual-score"):
        assert f"Running stage '{stage}@demo'" not in log, stage
    assert "Running stage 'tricl-encode@demo'" in log
    hyper = run([sys.executable, "-m", "dvc", "queue", "logs", "abl-no_hyper-s0"], dest,
                env).stdout
    # w/o Hyper changes the prompt only: TriCL (seed 0) is the workspace's
    assert "Running stage 'tricl-encode@demo'" not in hyper
    assert "Running stage 'sft-build@demo'" in hyper


def test_report_without_a_grid_says_what_to_run(tmp_path):
    from gala_core.cli import main

    (tmp_path / "empty").mkdir()
    import os

    cwd = os.getcwd()
    try:
        os.chdir(REPO_ROOT)
        assert main(["ablations", "report", "--prefix", "no-such-grid", "--out",
                     str(tmp_path / "out")]) == 2
    finally:
        os.chdir(cwd)
    assert not (tmp_path / "out").exists()


def test_each_loss_row_and_the_control_train_another_planner_on_other_input_features(repo):
    """Step 2 reaches the planner: at the same seed, a row that changes TriCL (w/o L_m, the
    untrained control) gives SFT records whose TriCL features differ from GaLa's and a planner
    whose weights differ, not only another G_k; GaLa (joint) keeps GaLa's SFT records and trains
    another planner."""
    from gala_core.pipeline.ablations import _read_parquet_at, experiments

    dest, _, _, _, table = repo
    arts = table["artifacts_md5"]
    same = table["benchmarks"]["demo"]["same_as_gala"]
    revs = {exp["name"]: exp["rev"] for exp in experiments(dest)}
    gala = {r["sample_id"]: r for r in _read_parquet_at(dest, "data/demo/sft/train.parquet",
                                                        revs["abl-gala-s0"])}
    assert any(r["tricl_node"] for r in gala.values())
    for row in ("no_lm", "untrained"):
        name = f"abl-{row}-s0"
        assert name not in same["model"] and name not in same["sft"], name
        assert arts[name]["demo"]["model"] != arts["abl-gala-s0"]["demo"]["model"], name
        records = _read_parquet_at(dest, "data/demo/sft/train.parquet", revs[name])
        changed = sum(r["tricl_node"] != gala[r["sample_id"]]["tricl_node"] for r in records)
        assert changed == len(records) == len(gala), (name, changed)
    assert "abl-joint-s0" in same["sft"] and "abl-joint-s0" not in same["model"]
    assert arts["abl-joint-s0"]["demo"]["model"] != arts["abl-gala-s0"]["demo"]["model"]
    assert "experiments whose planner is GaLa's at the same seed: none" in \
        (dest / "data/report/table2.md").read_text()
