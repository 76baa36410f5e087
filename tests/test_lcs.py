"""ActPlan-1K LCS metric: DP properties, hand-made embeddings, real-model equality to upstream."""

from __future__ import annotations

import itertools
import time
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gala_core.evaluation.lcs import finetuning_lcs_pairs, lcs_length, lcs_score, lcs_scores
from gala_core.evaluation.upstream_lcs import UpstreamLCS, upstream_text_score
from tests.support.paths import missing_data

# ---------------------------------------------------------------- reference DPs

def textbook_lcs(match: np.ndarray) -> int:
    n, m = match.shape
    dp = [[0] * (m + 1) for _ in range(n + 1)]
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            if match[i - 1, j - 1]:
                dp[i][j] = dp[i - 1][j - 1] + 1
            else:
                dp[i][j] = max(dp[i - 1][j], dp[i][j - 1])
    return dp[n][m]


def brute_force_lcs(match: np.ndarray) -> int:
    """Largest k with rows i1<..<ik and columns j1<..<jk all matching (small sizes only)."""
    n, m = match.shape
    for k in range(min(n, m), 0, -1):
        for rows in itertools.combinations(range(n), k):
            for cols in itertools.combinations(range(m), k):
                if all(match[r, c] for r, c in zip(rows, cols)):
                    return k
    return 0


small_matrices = st.tuples(st.integers(0, 5), st.integers(0, 5)).flatmap(
    lambda shape: arrays(np.bool_, shape))
medium_matrices = st.tuples(st.integers(0, 14), st.integers(0, 40)).flatmap(
    lambda shape: arrays(np.bool_, shape))


@settings(max_examples=300, deadline=None)
@given(small_matrices)
def test_dp_equals_brute_force(match):
    assert lcs_length(match) == brute_force_lcs(match)


@settings(max_examples=300, deadline=None)
@given(medium_matrices)
def test_dp_equals_textbook_and_is_symmetric(match):
    value = lcs_length(match)
    assert value == textbook_lcs(match)
    assert value == lcs_length(match.T)
    assert 0 <= value <= min(match.shape)


@settings(max_examples=200, deadline=None)
@given(medium_matrices, st.data())
def test_dp_monotone_in_matches(match, data):
    if match.size == 0:
        return
    i = data.draw(st.integers(0, match.shape[0] - 1))
    j = data.draw(st.integers(0, match.shape[1] - 1))
    more = match.copy()
    more[i, j] = True
    assert lcs_length(match) <= lcs_length(more) <= lcs_length(match) + 1


def test_dp_special_matrices():
    assert lcs_length(np.ones((7, 3), bool)) == 3
    assert lcs_length(np.eye(6, dtype=bool)) == 6
    assert lcs_length(np.fliplr(np.eye(6, dtype=bool))) == 1
    assert lcs_length(np.zeros((4, 0), bool)) == 0
    with pytest.raises(ValueError):
        lcs_length(np.ones(3, bool))


def test_dp_bounded_time_10000_by_50():
    rng = np.random.default_rng(0)
    match = rng.random((10_000, 50)) < 0.05
    t0 = time.perf_counter()
    value = lcs_length(match)
    assert time.perf_counter() - t0 < 2.0
    assert 0 < value <= 50
    # spot-check against the textbook DP on a slice
    assert lcs_length(match[:300]) == textbook_lcs(match[:300])


# ---------------------------------------------------------------- hand-made embeddings

class FakeEmbedder:
    """Maps strings to given unit vectors; counts encode calls."""

    def __init__(self, vectors: dict[str, list[float]]):
        self.vectors = {k: np.asarray(v, np.float32) / np.linalg.norm(v) for k, v in
                        vectors.items()}
        self.calls: list[list[str]] = []

    def encode(self, texts):
        self.calls.append(list(texts))
        return np.stack([self.vectors[t] for t in texts])


def _unit(angle_cos: float) -> list[float]:
    return [angle_cos, float(np.sqrt(1.0 - angle_cos ** 2))]


FAKE = {
    "a": [1, 0, 0, 0], "a'": [0.9, float(np.sqrt(1 - 0.81)), 0, 0],  # cos(a, a') = 0.9
    "b": [0, 1, 0, 0], "c": [0, 0, 1, 0], "d": [0, 0, 0, 1],
}


def test_known_small_cases():
    emb = FakeEmbedder(FAKE)
    assert lcs_score(["a", "b", "c"], ["a", "b", "c"], emb) == 1.0
    assert lcs_score(["a", "b", "c"], ["a", "c"], emb) == pytest.approx(2 / 3)
    assert lcs_score(["a", "c"], ["a", "b", "c"], emb) == pytest.approx(2 / 3)
    assert lcs_score(["a", "b", "c"], ["c", "b", "a"], emb) == pytest.approx(1 / 3)
    assert lcs_score(["a'", "b", "d"], ["a", "b", "c", "d"], emb) == pytest.approx(3 / 4)
    assert lcs_score(["d", "d", "d"], ["a", "b"], emb) == 0.0
    # repeated candidate step can match only once per reference position
    assert lcs_score(["b", "b", "b"], ["b"], emb) == pytest.approx(1 / 3)
    # a stricter threshold turns a ~ a' off
    assert lcs_score(["a'", "b"], ["a", "b"], emb, threshold=0.95) == pytest.approx(1 / 2)


def test_threshold_is_inclusive():
    emb = FakeEmbedder({"x": [1, 0], "at": _unit(0.8), "below": _unit(0.79999)})
    assert float(emb.vectors["x"] @ emb.vectors["at"]) == pytest.approx(0.8, abs=1e-7)
    assert lcs_score(["x"], ["at"], emb) == 1.0
    assert lcs_score(["x"], ["below"], emb) == 0.0


def test_similarity_need_not_be_transitive():
    # p ~ q and q ~ r (cos 0.9), but p !~ r (cos 0.62)
    theta = np.arccos(0.9)
    emb = FakeEmbedder({"p": [1, 0], "q": [np.cos(theta), np.sin(theta)],
                        "r": [np.cos(2 * theta), np.sin(2 * theta)]})
    assert lcs_score(["p", "r"], ["q", "q"], emb) == 1.0
    assert lcs_score(["p", "r"], ["r", "p"], emb) == pytest.approx(1 / 2)


def test_empty_plans():
    emb = FakeEmbedder(FAKE)
    assert lcs_score([], [], emb) == 1.0
    assert lcs_score([], ["a"], emb) == 0.0
    assert lcs_score(["a", "b"], [], emb) == 0.0
    assert lcs_scores([], emb) == []


def test_rejects_plain_strings():
    emb = FakeEmbedder(FAKE)
    with pytest.raises(TypeError):
        lcs_score("a b", ["a"], emb)
    with pytest.raises(TypeError):
        lcs_score(["a", 3], ["a"], emb)


def test_batched_embeds_each_distinct_step_once():
    emb = FakeEmbedder(FAKE)
    pairs = [(["a", "b"], ["a", "c"]), (["c", "a", "a"], ["d"]), ([], ["b"]), (["a'"], ["a"])]
    scores = lcs_scores(pairs, emb)
    assert len(emb.calls) == 1
    assert sorted(emb.calls[0]) == sorted(set(emb.calls[0])) == ["a", "a'", "b", "c", "d"]
    assert scores == pytest.approx([1 / 2, 0.0, 0.0, 1.0])
    assert scores == [lcs_score(c, r, FakeEmbedder(FAKE)) for c, r in pairs]


def test_bounded_time_10000_step_candidate():
    rng = np.random.default_rng(1)
    steps = [f"s{i}" for i in range(400)]
    emb = FakeEmbedder({s: rng.normal(size=16) for s in steps})
    candidate = [steps[i] for i in rng.integers(0, 400, 10_000)]
    reference = steps[:50]
    t0 = time.perf_counter()
    score = lcs_score(candidate, reference, emb)
    assert time.perf_counter() - t0 < 5.0
    assert 0.0 < score <= 50 / 10_000


class _NearBoundaryModel:
    """Stands in for a SentenceTransformer: its one-string cosine differs from the batch's."""

    def __init__(self, vectors):
        self.vectors = vectors

    def encode(self, text, convert_to_tensor=False, show_progress_bar=None):
        import torch

        return torch.tensor(self.vectors[text])


def test_near_threshold_cells_use_upstream_cosine():
    emb = FakeEmbedder({"x": [1, 0], "y": _unit(0.800001)})  # batched: match
    emb.model = _NearBoundaryModel({"x": [1.0, 0.0], "y": _unit(0.799999)})  # upstream: not
    assert lcs_score(["x"], ["y"], emb) == 0.0
    assert lcs_score(["x"], ["y"], emb, boundary_margin=0) == 1.0


# ---------------------------------------------------------------- real model and data

@pytest.fixture(scope="module")
def embedder():
    from gala_core.embeddings import shared_embedder
    from gala_core.errors import GalaError

    try:
        return shared_embedder()
    except (ImportError, OSError, GalaError) as exc:  # model package or its files missing
        missing_data(f"all-MiniLM-L6-v2 embedder unavailable: {exc}")


@lru_cache(maxsize=1)
def _pairs(root: str):
    from gala_core.benchmarks.actplan1k.dataset import load_instances

    return finetuning_lcs_pairs(load_instances(root, progress=False)[0])


@pytest.fixture(scope="module")
def real_pairs(actplan_root):
    if not (actplan_root / "bleu-cls" / "data" / "finetuning_data.jsonl").is_file():
        missing_data(f"finetuning_data.jsonl missing under {actplan_root}")
    return _pairs(str(actplan_root))


def test_real_pair_count(real_pairs):
    # 321 rows x 2 planners, minus the 2 rows without a Gemini gold plan
    assert len(real_pairs) == 640
    assert {p.planner for p in real_pairs} == {"gpt", "gemini"}
    assert all(p.candidate and p.reference for p in real_pairs)


def test_identical_plans_score_one(embedder, real_pairs):
    golds = [p.reference for p in real_pairs[:20]]
    assert lcs_scores([(g, g) for g in golds], embedder) == [1.0] * len(golds)


def test_case_and_wording_matter_like_upstream(embedder):
    # raw strings are embedded: no lowercasing, so this is a real cosine, not 1.0
    model = UpstreamLCS(embedder.model)
    steps = ["walk_to(cabinet)", "WALK_TO(CABINET)", "open(cabinet)", "grab(apple)"]
    for a in steps:
        for b in steps:
            assert (lcs_score([a], [b], embedder) == 1.0) == model.is_similar(a, b)


def test_equal_to_upstream_on_real_pairs(embedder, real_pairs):
    # the cheapest pairs for upstream, plus a few random ones of moderate size
    by_cells = sorted(range(len(real_pairs)),
                      key=lambda k: len(real_pairs[k].candidate) * len(real_pairs[k].reference))
    rng = np.random.default_rng(0)
    moderate = [k for k in by_cells if len(real_pairs[k].candidate)
                * len(real_pairs[k].reference) <= 64]
    sample = sorted(set(by_cells[:5]) | set(rng.choice(moderate, 3, replace=False).tolist()))
    pairs = [(real_pairs[k].candidate, real_pairs[k].reference) for k in sample]
    ours = lcs_scores(pairs, embedder)
    upstream = UpstreamLCS(embedder.model)
    theirs = [upstream.score(c, r) for c, r in pairs]
    assert np.max(np.abs(np.array(ours) - np.array(theirs))) <= 1e-6
    assert any(0.0 < s < 1.0 for s in ours)  # the sample exercises partial matches


def test_upstream_text_splitting(embedder):
    # upstream splits on "\n" only; a trailing newline adds an empty step on both sides
    text = "walk_to(cabinet)\nopen(cabinet)\n"
    assert upstream_text_score(text, text, embedder.model) == 1.0
    assert lcs_score(text.split("\n"), text.split("\n"), embedder) == 1.0
