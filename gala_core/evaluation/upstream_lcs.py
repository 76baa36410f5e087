"""Re-implementation of upstream ActPlan-1K's LCS metric, kept slow on purpose.

Written from the public description/code of HKUST-KnowComp/ActPlan-1K ``auto_lcs/lcs.py``
(commit dd6585a64c06): the same algorithm, not a copy.  It is the reference that
``gala_core.evaluation.lcs`` must reproduce, used by ``measure/bench_lcs.py`` and ``tests/test_lcs.py``.

What it keeps from upstream, on purpose:
* every DP cell it visits encodes both step strings again, one string per ``encode`` call,
  with ``convert_to_tensor=True``, and compares ``util.cos_sim(a, b)[0][0] >= threshold``;
* memoised top-down recursion: on a match, ``1 + lcs(m-1, n-1)`` (no max with the other
  branches); otherwise ``max(lcs(m, n-1), lcs(m-1, n))``;
* score ``lcs / max(m, n)``, which raises ``ZeroDivisionError`` for two empty step lists;
* :func:`upstream_text_score` splits raw plan text with ``str.split("\\n")`` exactly as
  upstream does (no strip, no lowercasing).
"""

from __future__ import annotations

import sys

import numpy as np


class UpstreamLCS:
    """Upstream's ``is_similar`` + ``lcs`` over a SentenceTransformer ``model``."""

    def __init__(self, model, threshold: float = 0.8):
        self.model = model
        self.threshold = threshold
        self.similarity_calls = 0

    def is_similar(self, str_a: str, str_b: str) -> bool:
        from sentence_transformers import util

        self.similarity_calls += 1
        emb_a = self.model.encode(str_a, convert_to_tensor=True, show_progress_bar=False)
        emb_b = self.model.encode(str_b, convert_to_tensor=True, show_progress_bar=False)
        cosine = util.cos_sim(emb_a, emb_b).cpu().numpy()
        return bool(cosine[0][0] >= self.threshold)

    def lcs(self, x: list[str], y: list[str], m: int, n: int, memo: np.ndarray) -> float:
        if m == 0 or n == 0:
            return 0
        if memo[m][n] != -1:
            return memo[m][n]
        if self.is_similar(x[m - 1], y[n - 1]):
            memo[m][n] = 1 + self.lcs(x, y, m - 1, n - 1, memo)
            return memo[m][n]
        memo[m][n] = max(self.lcs(x, y, m, n - 1, memo), self.lcs(x, y, m - 1, n, memo))
        return memo[m][n]

    def score(self, candidate: list[str], reference: list[str]) -> float:
        m, n = len(candidate), len(reference)
        memo = np.zeros((m + 1, n + 1)) - 1.0
        # upstream relies on Python's default limit; depth is at most m + n
        limit = sys.getrecursionlimit()
        sys.setrecursionlimit(max(limit, m + n + 100))
        try:
            value = self.lcs(candidate, reference, m, n, memo)
        finally:
            sys.setrecursionlimit(limit)
        return float(value / max(m, n))


def upstream_score(candidate: list[str], reference: list[str], model,
                   threshold: float = 0.8) -> float:
    """Upstream LCS score of two step lists."""
    return UpstreamLCS(model, threshold).score(list(candidate), list(reference))


def upstream_text_score(candidate_text: str, reference_text: str, model,
                        threshold: float = 0.8) -> float:
    """Upstream LCS score of two raw plan texts, split on ``"\\n"`` like upstream."""
    return upstream_score(candidate_text.split("\n"), reference_text.split("\n"), model,
                          threshold)
