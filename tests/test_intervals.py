"""paired_bootstrap_diff: known answers, pairing, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest

from gala_core.evaluation.intervals import paired_bootstrap_diff


def test_constant_difference_has_a_zero_width_interval():
    a = [0.9, 0.2, 0.5, 0.7]
    b = [0.6, -0.1, 0.2, 0.4]  # a - b = 0.3 on every instance
    out = paired_bootstrap_diff(a, b, n_boot=500, seed=1)
    assert out["diff"] == pytest.approx(0.3)
    assert out["low"] == pytest.approx(0.3) and out["high"] == pytest.approx(0.3)


def test_interval_matches_the_normal_approximation_of_a_binary_difference():
    # 60 of 200 paired differences are 1, the rest 0: mean 0.3, standard error
    # sqrt(0.3 * 0.7 / 200) = 0.0324; the 95 % interval is about 0.3 +- 1.96 * 0.0324
    d = np.array([1.0] * 60 + [0.0] * 140)
    out = paired_bootstrap_diff(d, np.zeros_like(d), n_boot=20_000, seed=0)
    se = np.sqrt(0.3 * 0.7 / 200)
    assert out["diff"] == pytest.approx(0.3)
    assert out["low"] == pytest.approx(0.3 - 1.96 * se, abs=0.01)
    assert out["high"] == pytest.approx(0.3 + 1.96 * se, abs=0.01)


def test_pairing_removes_the_shared_instance_variance():
    rng = np.random.default_rng(3)
    hardness = rng.normal(0, 5, size=100)  # large per-instance effect, shared by both systems
    a, b = hardness + 1.0 + rng.normal(0, 0.1, 100), hardness + rng.normal(0, 0.1, 100)
    out = paired_bootstrap_diff(a, b, n_boot=2000, seed=0)
    assert 0.9 < out["low"] < out["diff"] < out["high"] < 1.1


def test_seed_columns_are_averaged_per_instance_and_the_result_is_deterministic():
    a = np.array([[1, 1, 0], [1, 0, 0], [1, 1, 1]], dtype=float)
    b = np.zeros_like(a)
    first = paired_bootstrap_diff(a, b, n_boot=300, seed=7)
    assert first == paired_bootstrap_diff(a, b, n_boot=300, seed=7)
    assert first["diff"] == pytest.approx(2 / 3) and first["n"] == 3


@pytest.mark.parametrize("a, b, n_boot", [([1.0], [1.0, 2.0], 10), ([], [], 10), ([1.0], [0.0], 0)])
def test_bad_inputs_say_what_is_wrong(a, b, n_boot):
    with pytest.raises(ValueError):
        paired_bootstrap_diff(a, b, n_boot=n_boot)


def test_two_level_constant_difference_has_a_zero_width_interval():
    from gala_core.evaluation.intervals import two_level_bootstrap_diff

    b = np.random.default_rng(0).uniform(0, 1, size=(30, 3))
    out = two_level_bootstrap_diff(b + 0.25, b, n_boot=500, seed=1)
    assert out["diff"] == pytest.approx(0.25)
    assert out["low"] == pytest.approx(0.25) and out["high"] == pytest.approx(0.25)
    assert out["per_seed"] == pytest.approx([0.25] * 3) and (out["n"], out["seeds"]) == (30, 3)


def test_a_seed_to_seed_swing_widens_the_two_level_interval_not_the_instance_one():
    """B's seeds differ from A's by +3, -3, 0 on every instance: pooled per instance the
    difference is 0 everywhere (a zero-width instance-only interval); resampling the seeds
    sees the swing. Drawing 3 of {+3, -3, 0} with replacement, the mean is -3 (and +3) with
    probability 1/27 = 3.7 % > 2.5 %, so the 95 % interval is exactly [-3, 3]."""
    from gala_core.evaluation.intervals import two_level_bootstrap_diff

    rng = np.random.default_rng(2)
    b = rng.uniform(0, 10, size=(50, 3))
    a = b + np.array([3.0, -3.0, 0.0])
    pooled = paired_bootstrap_diff(a, b, n_boot=4000, seed=0)
    assert pooled["low"] == pytest.approx(0.0, abs=1e-9)
    assert pooled["high"] == pytest.approx(0.0, abs=1e-9)
    out = two_level_bootstrap_diff(a, b, n_boot=4000, seed=0)
    assert out["diff"] == pytest.approx(0.0, abs=1e-9)
    assert out["per_seed"] == pytest.approx([3.0, -3.0, 0.0])
    assert out["low"] == pytest.approx(-3.0) and out["high"] == pytest.approx(3.0)


def test_with_one_seed_the_two_level_interval_is_the_instance_interval():
    from gala_core.evaluation.intervals import two_level_bootstrap_diff

    d = np.array([1.0] * 60 + [0.0] * 140)[:, None]
    out = two_level_bootstrap_diff(d, np.zeros_like(d), n_boot=20_000, seed=0)
    ref = paired_bootstrap_diff(d, np.zeros_like(d), n_boot=20_000, seed=0)
    assert out["diff"] == pytest.approx(0.3)
    assert (out["low"], out["high"]) == pytest.approx((ref["low"], ref["high"]), abs=0.006)
    again = two_level_bootstrap_diff(d, np.zeros_like(d), n_boot=20_000, seed=0)
    assert again == out


@pytest.mark.parametrize("a, b, n_boot", [([[1.0]], [[1.0, 2.0]], 10), ([1.0, 2.0], [1.0, 2.0], 10),
                                          (np.zeros((0, 2)), np.zeros((0, 2)), 10),
                                          ([[1.0]], [[0.0]], 0)])
def test_two_level_bad_inputs_say_what_is_wrong(a, b, n_boot):
    from gala_core.evaluation.intervals import two_level_bootstrap_diff

    with pytest.raises(ValueError):
        two_level_bootstrap_diff(a, b, n_boot=n_boot)
