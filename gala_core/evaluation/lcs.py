"""ActPlan-1K's automatic LCS metric, computed once per distinct step instead of once per DP cell.

Upstream definition (HKUST-KnowComp/ActPlan-1K, ``auto_lcs/lcs.py`` with the pair builders
``auto_lcs/generate_sentence_pair.py`` / ``generate_sentence_pair_gemini.py``, commit
dd6585a64c06, read through the public code index):

* Steps: ``candidate.split("\\n")`` and ``reference.split("\\n")`` on the raw plan-file text.
  No lowercasing, no stripping (a trailing newline becomes an empty-string step there).
  Here the caller passes step lists; the pipeline gets them from
  :func:`gala_core.data.plans.split_steps`, which also handles the one-line
  ``action(a) action(b)`` style of ``finetuning_data.jsonl`` and drops empty steps.
* Equality: ``SentenceTransformer("all-MiniLM-L6-v2")``; ``is_similar(a, b)`` encodes each
  string on its own (``convert_to_tensor=True``), takes ``util.cos_sim`` (L2-normalise, then
  dot product, float32) and returns ``cosine >= 0.8`` (inclusive; a float32 numpy scalar
  against a Python float, i.e. compared in float32 under numpy >= 2, as we do).  The raw strings are
  embedded, case and punctuation included.
* LCS: memoised top-down recursion ``lcs(X, Y, m, n)``; when ``is_similar(X[m-1], Y[n-1])``
  it returns ``1 + lcs(m-1, n-1)`` without looking at the other two branches, otherwise
  ``max(lcs(m, n-1), lcs(m-1, n))``.  That shortcut is exact for any boolean match matrix
  (dropping one row or column lowers an LCS by at most 1), so the bottom-up DP below gives
  the same length.  Every visited cell re-embeds both strings (~20 s per plan pair).
* Score: ``lcs / max(len(candidate), len(reference))``.
* Empty plans: upstream never sees an empty step list (``"".split("\\n") == [""]``, and
  ``"" vs ""`` is similar, so two empty texts score 1.0); an empty list would divide by zero
  when both are empty.  We define: both empty -> 1.0 (what upstream gives two empty texts),
  exactly one empty -> 0.0 (what upstream's formula gives, ``0 / max(m, n)``).
* Missing gold: upstream's pair builders use the candidate itself as reference when no gold
  file exists (score 1.0).  We do not invent gold: callers skip such pairs.

Our implementation: embed every distinct step of every pair in one batched
``embedder.encode`` call (unit vectors, so cosine = dot product), build the boolean matrix
``sim >= threshold`` per pair, then run the LCS DP row by row with numpy (see
:func:`lcs_length`).  Batched and padded encoding differs from upstream's one-string encoding
by ~1e-7 in cosine; cells within ``boundary_margin`` of the threshold are recomputed exactly
as upstream does (one-string encodes + ``util.cos_sim``) when the embedder exposes its
SentenceTransformer as ``.model``, so a cosine sitting on 0.8 cannot flip a decision.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_THRESHOLD = 0.8
DEFAULT_BOUNDARY_MARGIN = 1e-5  # 15x the largest batched-vs-single cosine gap seen (6.6e-7, CPU)


def lcs_length(match: np.ndarray) -> int:
    """Length of the longest common subsequence given ``match[i, j]`` = "step i ~ step j".

    Row recurrence: with ``prev`` the previous DP row (``prev[0] == 0``),
    ``c[j] = prev[j-1] + 1`` where ``match[i, j-1]`` else ``prev[j]``, and the new row is the
    running maximum of ``c``.  (When a cell matches, ``prev[j-1] + 1`` is never below the left
    neighbour, so ``max(left, c[j])`` equals the textbook recurrence in both cases.)  The loop
    runs over the shorter axis, so a 10,000 x 50 matrix is 50 vector operations.
    """
    match = np.asarray(match, dtype=bool)
    if match.ndim != 2:
        raise ValueError(f"match matrix must be 2-D, got shape {match.shape}")
    if match.shape[0] > match.shape[1]:
        match = match.T  # LCS is symmetric; iterate over the short side
    n_rows, n_cols = match.shape
    if n_rows == 0:
        return 0
    prev = np.zeros(n_cols + 1, dtype=np.int64)
    row = np.empty(n_cols + 1, dtype=np.int64)
    row[0] = 0
    for i in range(n_rows):
        c = np.where(match[i], prev[:-1] + 1, prev[1:])
        np.maximum.accumulate(c, out=row[1:])
        prev, row = row, prev
    return int(prev[-1])


def _check_steps(steps: Sequence[str], name: str) -> list[str]:
    if isinstance(steps, str):
        raise TypeError(f"{name} must be a list of step strings, not one string "
                        "(split it with gala_core.data.plans.split_steps)")
    steps = list(steps)
    for s in steps:
        if not isinstance(s, str):
            raise TypeError(f"{name} holds a {type(s).__name__}, expected str steps")
    return steps


def _normalised_score(length: int, n_cand: int, n_ref: int) -> float:
    if n_cand == 0 and n_ref == 0:
        return 1.0
    return length / max(n_cand, n_ref)


#: See :func:`lcs_scores`: longer step texts are embedded apart from the others.
LONG_STEP_CHARS = 120
#: Distinct texts of one pair whose near-threshold cells are rechecked with one-string encodes
#: (each a MiniLM pass). Shipped pairs need at most 2; a hostile plan would need hundreds.
MAX_EXACT_TEXTS = 32


class _ExactCosine:
    """Upstream's cosine for one string pair: one-string encodes, ``util.cos_sim``. The model
    is fetched on the first recheck (an embedder loads it lazily: most runs need none)."""

    def __init__(self, get_model):
        self.get_model = get_model
        self._vecs: dict[str, object] = {}

    def _vec(self, text: str):
        if text not in self._vecs:
            from gala_core.embeddings import torch_threads

            with torch_threads(1):  # as the shared embedder's own calls (embeddings.py)
                self._vecs[text] = self.get_model().encode(text, convert_to_tensor=True,
                                                           show_progress_bar=False)
        return self._vecs[text]

    def __call__(self, a: str, b: str) -> np.float32:
        from sentence_transformers import util

        return util.cos_sim(self._vec(a), self._vec(b)).cpu().numpy()[0][0]


def _exact_cosine_for(embedder) -> _ExactCosine | None:
    from gala_core.embeddings import TextEmbedder

    if isinstance(embedder, TextEmbedder):  # without touching .model, which would load it
        return _ExactCosine(lambda: embedder.model)
    model = getattr(embedder, "model", None)
    if model is None or not callable(getattr(model, "encode", None)):
        return None
    return _ExactCosine(lambda: model)


def lcs_scores(pairs: Sequence[tuple[Sequence[str], Sequence[str]]], embedder,
               threshold: float = DEFAULT_THRESHOLD, *,
               boundary_margin: float = DEFAULT_BOUNDARY_MARGIN) -> list[float]:
    """ActPlan-1K LCS score of each ``(candidate_steps, reference_steps)`` pair.

    All distinct steps of all pairs are embedded in one ``embedder.encode`` call (the
    embedder must return L2-normalised rows).  Set ``boundary_margin=0`` to skip the exact
    recheck of near-threshold cells.
    """
    checked = [(_check_steps(c, "candidate_steps"), _check_steps(r, "reference_steps"))
               for c, r in pairs]
    distinct = sorted({s for c, r in checked for s in (*c, *r)})
    index = {s: i for i, s in enumerate(distinct)}
    # Texts longer than any real step (the longest shipped one has 65 characters) are embedded
    # in a call of their own first: in one batch, one 500-character step pads every other
    # step to its length (a hostile plan then costs seconds). The embedder caches them, so
    # the call below reuses their vectors, and real plans keep their single batch.
    long_texts = [s for s in distinct if len(s) > LONG_STEP_CHARS]
    if long_texts and len(long_texts) < len(distinct):
        embedder.encode(long_texts)
    vecs = np.asarray(embedder.encode(distinct), dtype=np.float32) if distinct else None
    exact = _exact_cosine_for(embedder) if boundary_margin > 0 else None
    thr = np.float32(threshold)

    scores: list[float] = []
    for cand, ref in checked:
        if not cand or not ref:
            scores.append(_normalised_score(0, len(cand), len(ref)))
            continue
        ci = np.fromiter((index[s] for s in cand), dtype=np.int64, count=len(cand))
        ri = np.fromiter((index[s] for s in ref), dtype=np.int64, count=len(ref))
        sim = vecs[ci] @ vecs[ri].T
        match = sim >= thr
        if exact is not None:
            rechecked: set[str] = set()
            for i, j in zip(*np.nonzero(np.abs(sim - thr) <= boundary_margin)):
                new = {cand[i], ref[j]} - rechecked
                if len(rechecked) + len(new) > MAX_EXACT_TEXTS:
                    break  # bounded cost: the batch cosine stands for the remaining cells
                rechecked |= new
                match[i, j] = exact(cand[i], ref[j]) >= thr
        scores.append(_normalised_score(lcs_length(match), len(cand), len(ref)))
    return scores


def lcs_score(candidate_steps: Sequence[str], reference_steps: Sequence[str], embedder,
              threshold: float = DEFAULT_THRESHOLD, *,
              boundary_margin: float = DEFAULT_BOUNDARY_MARGIN) -> float:
    """ActPlan-1K LCS score of one candidate plan against one reference plan (step lists)."""
    return lcs_scores([(candidate_steps, reference_steps)], embedder, threshold,
                      boundary_margin=boundary_margin)[0]


@dataclass(frozen=True)
class LcsPair:
    """One shipped (plan, gold) pair: a GPT-4V or Gemini plan and its reference gold plan."""

    sample_id: str
    planner: str         # "gpt" (GPT-4V) or "gemini" (Gemini-Pro-1.5)
    correct: bool        # human label: plan found under pos_* (True) or neg_* (False)
    candidate: list[str]
    reference: list[str]


def finetuning_lcs_pairs(samples: list[dict]) -> list[LcsPair]:
    """The shipped (plan, gold) step-list pairs of ActPlan-1K samples rows, paired by the
    evaluation convention (GPT-4V vs gold style 1, Gemini vs 2).

    Instances without a gold plan or without a plan for that planner are skipped (upstream
    would have scored the plan against itself).
    """
    from gala_core.data.sources import LABELS, SHIPPED_SOURCES

    planners = {"gpt4v": "gpt", "gemini": "gemini"}
    pairs: list[LcsPair] = []
    for s in samples:
        for source, planner in planners.items():
            plan_col, ref_col = SHIPPED_SOURCES[source]
            label = s[LABELS[source]]
            if s[plan_col] and s[ref_col] and label is not None:
                pairs.append(LcsPair(s["sample_id"], planner, label, s[plan_col], s[ref_col]))
    return pairs
