"""Table 2's arithmetic: rows from params, seeds pooled, paired intervals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from gala_core.evaluation.ablations import (
    ROWS,
    ROWS_BY_KEY,
    Run,
    benchmark_table,
    compare_rows,
    diff_rows,
    markdown,
    row_of,
    seed_of,
    seed_overrides,
)
from gala_core.evaluation.intervals import paired_bootstrap_diff, two_level_bootstrap_diff


def _params(knowledge="refined", losses=("n", "g", "m"), seed=0, untrained=False):
    return {"sft": {"knowledge": knowledge},
            "tricl": {"losses": list(losses), "seed": seed, "untrained": untrained},
            "finetune": {"seed": seed}, "planner": {"seed": seed}}


def _set(params, key, value):
    """``params[a][b]... = value`` for a dotted key, as ``-S key=value`` sets it."""
    *parents, name = key.split(".")
    node = params
    for part in parents:
        node = node.setdefault(part, {})
    node[name] = value.strip("[]").split(",") if value.startswith("[") else value


def _runs(row, values_by_seed, variants=None):
    """Runs of ``row``: ``values_by_seed[s][i]`` is instance i's exec = lcs = corr."""
    out = []
    for seed, values in values_by_seed.items():
        scores = {f"s{i:03d}": {"variant": (variants[i] if variants else "normal"),
                                "exec": v, "lcs": v, "corr": v} for i, v in enumerate(values)}
        out.append(Run(row, seed, f"abl-{row}-s{seed}", scores, {"tricl": 0.5, "text": 0.4}))
    return out


@pytest.mark.parametrize("row", ROWS, ids=[r.key for r in ROWS])
def test_each_rows_overrides_select_that_row_and_only_it(row):
    params = _params()
    for override in row.overrides():
        _set(params, *override.split("="))
    assert row_of(params) is row
    assert [r for r in ROWS if r.matches(params)] == [row]


@pytest.mark.parametrize("row", ROWS, ids=[r.key for r in ROWS])
def test_every_rows_settings_are_blanked_in_the_grid_fingerprint(row):
    """The fingerprint that refuses mixed grids must ignore what a row sets (the control's
    tricl.untrained included) and the seed keys, and nothing else."""
    from gala_core.evaluation.ablations import ROW_KEYS
    from gala_core.pipeline.ablations import _grid_fingerprint

    params = _params()
    for override in row.overrides():
        key, value = override.split("=")
        assert key in ROW_KEYS
        _set(params, key, value)
    params["tricl"]["seed"] = params["finetune"]["seed"] = params["planner"]["seed"] = 2
    assert _grid_fingerprint(params) == _grid_fingerprint(_params())
    params["tricl"]["epochs"] = 1
    assert _grid_fingerprint(params) != _grid_fingerprint(_params())


def test_a_params_set_outside_the_grid_is_no_row_and_mixed_seeds_are_no_seed():
    assert row_of(_params(knowledge="raw")) is None
    assert row_of(_params(losses=("n",))) is None
    # the control differs from GaLa in tricl.untrained alone
    assert row_of(_params(untrained=True)).key == "untrained"
    assert row_of(_params()).key == "gala"
    # the joint row differs from GaLa in finetune.joint.enabled alone
    joint = _params()
    joint["finetune"]["joint"] = {"enabled": True, "tricl_weight": 0.5}
    assert row_of(joint).key == "joint" and ROWS_BY_KEY["joint"].title == "GaLa (joint)"
    joint["finetune"]["joint"]["enabled"] = False
    assert row_of(joint).key == "gala"
    assert seed_of(_params(seed=2)) == 2
    mixed = _params(seed=1)
    mixed["planner"]["seed"] = 0
    assert seed_of(mixed) is None
    assert seed_overrides(3) == ["tricl.seed=3", "finetune.seed=3", "planner.seed=3"]


def test_a_constant_difference_has_that_difference_as_its_zero_width_interval():
    gala = _runs("gala", {0: [0.5, 0.2, 1.0, 0.0], 1: [0.4, 0.6, 0.8, 0.2]})
    other = _runs("no_lg", {0: [0.4, 0.1, 0.9, -0.1], 1: [0.3, 0.5, 0.7, 0.1]})  # -0.1 each
    out = compare_rows(gala, other, "normal", "exec", n_boot=500)
    assert out == {"diff": -10.0, "low": -10.0, "high": -10.0, "n": 4, "seeds": [0, 1],
                   "per_seed": [-10.0, -10.0], "instance_only": {"low": -10.0, "high": -10.0}}
    assert compare_rows(gala, other, "normal", "lcs", n_boot=500)["diff"] == pytest.approx(-0.1)


def test_seeds_are_paired_by_value_and_both_seeds_and_instances_resampled():
    rng = np.random.default_rng(0)
    g = {s: rng.integers(0, 2, 40).astype(float).tolist() for s in (0, 1, 2)}
    o = {s: rng.integers(0, 2, 40).astype(float).tolist() for s in (2, 0, 1)}
    out = compare_rows(_runs("gala", g), _runs("no_hyper", o), "normal", "corr", n_boot=2000)
    # the same bootstraps on the (instances x seeds) matrices, seed s against seed s
    a = np.array([o[s] for s in (0, 1, 2)]).T * 100
    b = np.array([g[s] for s in (0, 1, 2)]).T * 100
    ref = two_level_bootstrap_diff(a, b, n_boot=2000, seed=0)
    pooled = paired_bootstrap_diff(a, b, n_boot=2000, seed=0)
    assert out["diff"] == pytest.approx(ref["diff"], abs=0.01)
    assert (out["low"], out["high"]) == pytest.approx((ref["low"], ref["high"]), abs=0.01)
    assert (out["instance_only"]["low"], out["instance_only"]["high"]) == pytest.approx(
        (pooled["low"], pooled["high"]), abs=0.01)
    assert out["diff"] == pytest.approx((a - b).mean(), abs=0.01)
    assert out["per_seed"] == pytest.approx(list((a - b).mean(axis=0)), abs=0.01)
    # a seed only one row ran is left out of the pairing
    fewer = compare_rows(_runs("gala", g), _runs("no_hyper", {0: o[0]}), "normal", "corr",
                         n_boot=200)
    assert fewer["seeds"] == [0]
    assert fewer["diff"] == pytest.approx(100 * (np.mean(o[0]) - np.mean(g[0])), abs=0.01)


def test_a_row_that_differs_only_by_a_seed_to_seed_swing_is_no_difference():
    """w/o L_g is GaLa + 6 points at seed 0, - 6 at seed 1, GaLa at seed 2, on every instance:
    pooled per instance there is no variation at all (the instance-only interval is [0, 0]),
    but the swing between training runs makes the row's interval [-6, 6] (a mean of three
    seeds drawn with replacement is -6 or +6 with probability 1/27 each, above 2.5 %)."""
    rng = np.random.default_rng(4)
    base = {s: rng.uniform(0.2, 0.8, 60) for s in (0, 1, 2)}
    swing = {0: 0.06, 1: -0.06, 2: 0.0}
    gala = _runs("gala", {s: v.tolist() for s, v in base.items()})
    other = _runs("no_lg", {s: (v + swing[s]).tolist() for s, v in base.items()})
    out = compare_rows(gala, other, "normal", "exec", n_boot=4000)
    assert out["instance_only"] == {"low": 0.0, "high": 0.0}
    assert out["diff"] == pytest.approx(0.0, abs=1e-6)
    assert out["per_seed"] == pytest.approx([6.0, -6.0, 0.0])
    assert (out["low"], out["high"]) == pytest.approx((-6.0, 6.0))
    # and the table carries the per-seed figures and says what its interval is
    from gala_core.evaluation.ablations import INTERVAL

    assert "seeds" in INTERVAL and "instances" in INTERVAL and "two-level" in INTERVAL
    row = benchmark_table(gala + other, ["normal"], n_boot=500)[1]
    assert row["cells"]["normal"]["exec"]["vs_gala"]["per_seed"] == pytest.approx(
        [6.0, -6.0, 0.0])


def test_the_grid_refuses_a_dirty_tree_naming_the_files(tmp_path):
    import subprocess

    from gala_core.errors import GalaError
    from gala_core.pipeline.ablations import queue
    from gala_core.provenance import dirty_files, require_clean

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True,
                       env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
                            "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t",
                            "HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})

    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "params.yaml").write_text("a: 1\n")
    git("init", "-q")
    git("add", "-A")
    git("commit", "-qm", "init")
    head = require_clean(tmp_path)
    assert len(head) == 40
    # what the pipeline writes itself is not a dirty tree
    (tmp_path / "data" / "demo").mkdir(parents=True)
    (tmp_path / "data" / "demo" / "out.json").write_text("{}")
    (tmp_path / "params.yaml").write_text("a: 2\n")
    (tmp_path / "dvc.lock").write_text("")
    assert dirty_files(tmp_path) == [] and require_clean(tmp_path) == head
    (tmp_path / "code.py").write_text("x = 2\n")
    (tmp_path / "new.py").write_text("")
    assert dirty_files(tmp_path) == ["code.py", "new.py"]
    assert dirty_files(tmp_path, untracked=False) == ["code.py"]
    with pytest.raises(GalaError, match=r"a Table 2 grid needs a clean tree.*code\.py, new\.py"):
        queue([], tmp_path)


def test_a_real_difference_is_an_interval_that_excludes_zero_and_noise_one_that_covers_it():
    rng = np.random.default_rng(1)
    base = rng.uniform(0.2, 0.8, 300)
    noise = {s: (base + rng.normal(0, 0.05, 300)).tolist() for s in (0, 1, 2)}
    worse = {s: (base - 0.05 + rng.normal(0, 0.05, 300)).tolist() for s in (0, 1, 2)}
    same = {s: (base + rng.normal(0, 0.05, 300)).tolist() for s in (0, 1, 2)}
    gala = _runs("gala", noise)
    drop = compare_rows(gala, _runs("no_lm", worse), "normal", "lcs", n_boot=4000)
    tie = compare_rows(gala, _runs("no_ln", same), "normal", "lcs", n_boot=4000)
    assert drop["high"] < 0 and drop["diff"] == pytest.approx(-0.05, abs=0.01)
    assert tie["low"] < 0 < tie["high"]


def test_benchmark_table_means_over_seeds_splits_variants_and_quotes_the_paper():
    variants = ["counterfactual", "normal"] * 2
    gala = _runs("gala", {0: [1.0, 1.0, 0.0, 1.0], 1: [1.0, 0.0, 0.0, 1.0]}, variants)
    nohyper = _runs("no_hyper", {0: [0.0, 1.0, 0.0, 0.0], 1: [0.0, 0.0, 0.0, 1.0]}, variants)
    rows = benchmark_table(gala + nohyper, ["counterfactual", "normal"], n_boot=500,
                           with_paper=True)
    assert [r["row"] for r in rows] == ["gala", "no_hyper"]
    g, h = rows
    # counterfactual instances are 0 and 2: GaLa's exec per seed (1+0)/2, (1+0)/2
    assert g["cells"]["counterfactual"]["exec"] == {"mean": 50.0, "per_seed": [50.0, 50.0],
                                                    "n": 2}
    assert g["cells"]["normal"]["corr"]["mean"] == 75.0
    assert "vs_gala" not in g["cells"]["normal"]["corr"]
    # normal instances 1 and 3: GaLa 0.75, w/o Hyper (1+0+0+1)/4 = 0.5
    assert h["cells"]["normal"]["corr"]["vs_gala"]["diff"] == -25.0
    assert h["cells"]["counterfactual"]["exec"]["vs_gala"]["diff"] == -50.0
    assert g["paper"]["counterfactual"] == {"exec": 55.1, "lcs": 0.59, "corr": 37.2}
    assert g["probe"] == {"tricl": 0.5, "text": 0.4}
    text = markdown("ActPlan-1K, val, greedy", rows, ["counterfactual", "normal"])
    assert "| GaLa | 2 | 50.0 | 0.500 | 50.0 | 75.0 | 0.750 | 75.0 |" in text
    assert "| w/o Hyper | 2 | 0.0 (−50.0 [" in text
    assert "| w/o Hyper | 51.7 | 0.560 | 32.2 | 61.5 | 0.620 | 44.3 |" in text
    flat = diff_rows("actplan1k", "greedy", rows)
    assert len(flat) == 6 and {f["row"] for f in flat} == {ROWS_BY_KEY["no_hyper"].title}


def test_an_ambiguous_grid_is_an_error_and_a_row_without_gala_has_no_difference():
    twice = _runs("gala", {0: [1.0]}) + [Run("gala", 0, "abl-gala-s0-again", {"s000": {
        "variant": "normal", "exec": 1.0, "lcs": 1.0, "corr": 1.0}})]
    with pytest.raises(ValueError, match="two runs with one seed"):
        benchmark_table(twice, ["normal"])
    # without GaLa (a one-row smoke run) the row has its means and no difference
    alone = benchmark_table(_runs("no_lg", {0: [1.0]}), ["normal"])
    assert alone[0]["cells"]["normal"]["exec"]["mean"] == 100.0
    assert alone[0]["cells"]["normal"]["exec"]["vs_gala"] is None
    assert "(*) no GaLa run" in markdown("t", alone, ["normal"])
    with pytest.raises(ValueError, match="share no seed"):
        compare_rows(_runs("gala", {0: [1.0]}), _runs("no_lg", {1: [1.0]}), "normal", "exec")


def test_grid_cells_carry_each_rows_settings_and_bad_rows_or_seeds_are_clear_errors():
    from gala_core.errors import GalaError
    from gala_core.pipeline.ablations import grid

    cells = grid(["no_lg", "gala"], [0, 2], extra=["benchmark=[actplan1k]"])
    assert [c.name for c in cells] == ["abl-gala-s0", "abl-gala-s2", "abl-no_lg-s0",
                                       "abl-no_lg-s2"]
    assert cells[2].overrides == ("sft.knowledge=refined", "tricl.losses=[n,m]",
                                  "tricl.untrained=false", "tricl.seed=0", "finetune.seed=0",
                                  "planner.seed=0", "benchmark=[actplan1k]")
    with pytest.raises(GalaError, match="unknown Table 2 row.*no_such"):
        grid(["no_such"], [0])
    with pytest.raises(GalaError, match="seeds must be distinct"):
        grid(["gala"], [1, 1])


def test_the_joint_row_runs_on_the_tiny_planner_only(monkeypatch, capsys):
    from gala_core.cli import grid_rows
    from tests.support.paths import REPO_ROOT

    monkeypatch.chdir(REPO_ROOT)
    assert grid_rows(None, []) == [r.key for r in ROWS] and "joint" in grid_rows(None, [])
    internvl = grid_rows(None, ["finetune=internvl"])
    assert internvl == [r.key for r in ROWS if r.key != "joint"]
    assert "joint row (tiny planner only) is left out" in capsys.readouterr().out
    assert grid_rows(["gala", "no_hyper"], ["finetune=internvl"]) == ["gala", "no_hyper"]
    with pytest.raises(Exception, match="internvl backend has no joint training"):
        grid_rows(["joint"], ["finetune=internvl"])
