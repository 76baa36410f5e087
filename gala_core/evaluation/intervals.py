"""Confidence intervals for differences between two systems scored on the same instances.

:func:`paired_bootstrap_diff` resamples *instances* (with replacement) and recomputes the mean
difference of two paired score vectors, so the interval reflects the variability of the
instance sample while each resample keeps the pairing (system A and B on the same instances).
Percentile interval (Efron & Tibshirani 1993, §13.3).

:func:`two_level_bootstrap_diff` is for ``(instances, seeds)`` scores of two systems trained
once per seed: each resample draws seeds with replacement (a seed's column of both systems
together) and, independently, instances with replacement, and averages the differences over
the drawn cells, so a difference that swings from one training run to the next widens the
interval instead of being averaged away per instance (a two-stage bootstrap of crossed
factors; Davison & Hinkley 1997, §3.8). With one seed it is :func:`paired_bootstrap_diff`'s
interval.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def paired_bootstrap_diff(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                          n_boot: int = 10_000, seed: int = 0, alpha: float = 0.05) -> dict:
    """Mean of ``a - b`` over paired instances with a percentile bootstrap interval.

    Args:
        a: scores of system A per instance, shape ``(n,)`` or ``(n, k)`` (``k`` seeds or
            repeats per instance: each instance's mean over its ``k`` values is resampled).
        b: scores of system B on the same instances, same shape as ``a``.
        n_boot (int, optional): bootstrap resamples. (default: ``10000``)
        seed (int, optional): seed of the resampling generator; same seed, same interval.
            (default: ``0``)
        alpha (float, optional): 1 - coverage of the interval. (default: ``0.05``)

    Returns:
        ``{"diff", "low", "high", "n", "n_boot", "alpha"}``: the observed mean difference and
        the ``alpha / 2`` and ``1 - alpha / 2`` percentiles of the resampled differences.

    Raises:
        ValueError: when the shapes differ, there are no instances, or ``n_boot < 1``.
    """
    a_arr, b_arr = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a_arr.shape != b_arr.shape:
        raise ValueError(f"paired scores need the same shape, got {a_arr.shape} and "
                         f"{b_arr.shape}")
    if a_arr.ndim == 0 or a_arr.shape[0] == 0:
        raise ValueError("no instances to bootstrap")
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    d = a_arr - b_arr
    per_instance = d.reshape(d.shape[0], -1).mean(axis=1)
    n = per_instance.shape[0]
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    means = per_instance[idx].mean(axis=1)
    low, high = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return {"diff": float(per_instance.mean()), "low": float(low), "high": float(high),
            "n": int(n), "n_boot": int(n_boot), "alpha": float(alpha)}


def two_level_bootstrap_diff(a: Sequence[Sequence[float]] | np.ndarray,
                             b: Sequence[Sequence[float]] | np.ndarray, n_boot: int = 10_000,
                             seed: int = 0, alpha: float = 0.05) -> dict:
    """Mean of ``a - b`` over instances and seeds with a percentile interval that resamples both.

    Args:
        a: scores of system A, shape ``(n, k)``: ``n`` instances x ``k`` seeds (column ``s`` of
            ``a`` and of ``b`` are paired: the two systems at one seed).
        b: scores of system B on the same instances and seeds, same shape as ``a``.
        n_boot (int, optional): bootstrap resamples. (default: ``10000``)
        seed (int, optional): seed of the resampling generator; same seed, same interval.
            (default: ``0``)
        alpha (float, optional): 1 - coverage of the interval. (default: ``0.05``)

    Returns:
        ``{"diff", "low", "high", "n", "seeds", "n_boot", "alpha", "per_seed"}``: the observed
        mean difference, the percentiles of the resampled means (seeds and instances drawn
        with replacement, independently, in every resample) and each seed's own mean
        difference.

    Raises:
        ValueError: when the shapes differ or are not 2-D, there are no instances or seeds, or
            ``n_boot < 1``.
    """
    a_arr, b_arr = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a_arr.shape != b_arr.shape:
        raise ValueError(f"paired scores need the same shape, got {a_arr.shape} and "
                         f"{b_arr.shape}")
    if a_arr.ndim != 2 or 0 in a_arr.shape:
        raise ValueError(f"two-level bootstrap needs (instances, seeds) scores, got shape "
                         f"{a_arr.shape}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    d = a_arr - b_arr
    n, k = d.shape
    rng = np.random.default_rng(seed)
    means = np.empty(n_boot)
    # in chunks: an (n_boot, n, k) gather at once would hold n_boot * n * k floats
    chunk = max(1, 2_000_000 // (n * k))
    for start in range(0, n_boot, chunk):
        m = min(chunk, n_boot - start)
        seeds = rng.integers(0, k, size=(m, k))
        inst = rng.integers(0, n, size=(m, n))
        # mean over drawn instances of each seed column, then over the drawn seeds
        col_means = d[inst].mean(axis=1)  # (m, k)
        means[start:start + m] = np.take_along_axis(col_means, seeds, axis=1).mean(axis=1)
    low, high = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return {"diff": float(d.mean()), "low": float(low), "high": float(high), "n": int(n),
            "seeds": int(k), "n_boot": int(n_boot), "alpha": float(alpha),
            "per_seed": [float(v) for v in d.mean(axis=0)]}
