"""TriCL is inductive by default: no benchmark trains it (or fits its projections) on val / test."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gala_core.config import select_benchmark
from gala_core.errors import ConfigError
from gala_core.params import compose
from gala_core.tricl.features import fit_mask

CONF = Path(__file__).resolve().parents[1] / "conf"
BENCHMARKS = sorted(p.stem for p in (CONF / "benchmark").glob("*.yaml"))
HELD_OUT = {"val", "test"}


def test_every_benchmark_config_is_found():
    # the three shipped ones at least: a glob that found nothing would pass vacuously
    assert {"demo", "actplan1k", "alfred"} <= set(BENCHMARKS)


@pytest.mark.parametrize("name", BENCHMARKS)
def test_no_composed_benchmark_trains_tricl_on_val_or_test(name):
    params = select_benchmark(compose(CONF, [f"benchmark=[{name}]"]), name)
    splits = params["tricl"]["train_splits"]
    splits = [splits] if isinstance(splits, str) else list(splits)
    assert splits and not HELD_OUT & set(splits), (
        f"conf/benchmark/{name}.yaml trains TriCL on {splits}: val / test must stay unseen")


def test_a_transductive_override_is_what_the_check_would_catch():
    """The check reads the value the stage reads: an override onto val shows up in it."""
    params = select_benchmark(compose(CONF, ["benchmark=[demo]",
                                             "+benchmarks.demo.tricl.train_splits=[train,val]"]),
                              "demo")
    assert HELD_OUT & set(params["tricl"]["train_splits"]) == {"val"}


def test_projections_fit_on_the_first_train_split():
    splits = ["train", "val", "train", "test"]
    assert fit_mask(splits, ["train"]).tolist() == [True, False, True, False]
    # a transductive config still fits the projections on train alone while train has rows
    assert fit_mask(splits, ["train", "val"]).tolist() == [True, False, True, False]


def test_an_empty_fit_split_falls_back_to_train_splits_never_to_val():
    # no train instance: the projections fit on what TriCL was trained on, not on every split
    assert fit_mask(["val", "extra", "test"], ["train", "extra"]).tolist() == [False, True,
                                                                               False]
    with pytest.raises(ConfigError, match=r"no instances in tricl.train_splits \['train'\].*"
                                          r"splits present: \['test', 'val'\]"):
        fit_mask(["val", "test", "val"], ["train"])
    assert fit_mask(["val"], ["train", "val"]).dtype == np.bool_
