"""Counterfactual scores of object attributes, r_j in [0, 1], and their BDDL ground truth.

GaLa Step 1 flags each attribute s_j of each object: near 0 when it is what the activity
normally has, near 1 when it is the counterfactual twist (burnt cookies, a stained teapot, a
basket that is not normally there). A scorer may read only what a planner reads: the object's
label, the attribute, and the instance's own task description (and frames). It never reads the
BDDL goal or the other variant's problem: those are the ground truth.

Ground truth (:func:`ground_truth`): in a counterfactual instance an object is positive when the
activity's normal problem lacks it or lacks one of its ``:init`` atoms (states, negated states,
relations; ``inroom`` and atoms naming the agent aside); an atom is positive when the normal
problem lacks it for that object. Object score = max r over its attributes.

The ``embedding`` scorer (default) turns each (label, attribute, task) into a few features read
from all-MiniLM-L6-v2 embeddings and from the task's wording, and maps them to [0, 1] with a
logistic regression fitted on the train split only. What separates positives, measured on train
by leave-activity-out cross-validation: most positives are objects the twist *adds*; the task
describes them in the scene but its goal section does not use them, and it often introduces
them with an additive cue ("there is also ..."). Features (:data:`FEATURES`):

- ``desc_cos`` / ``goal_cos``: max cosine of the label to the description sentences / to the
  goal sentences (those from the first that matches a goal marker on);
- ``first_cos``: cosine to the first sentence (the activity itself);
- ``desc_mention`` / ``goal_mention``: the label's words occur in the description / goal;
- ``mentions``: sentences naming the label, ``first_mention``: where it is first named (0..1);
- ``additive_cue``: a description sentence naming the label has an additive cue word;
- ``is_state``, ``negated``, ``is_inroom``: the attribute's kind;
- ``abnormality``: cosine of "something that is <attribute>" to the abnormal anchor phrases
  minus that to the normal ones (each distinct attribute embedded once);
- ``state_in_task``: a state attribute's word occurs in the task.

Each distinct label, sentence and attribute text is embedded once, so 100k attributes cost the
embeddings of their distinct texts plus one matrix product.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from gala_core.data.bddl import BddlProblem

FEATURES = ("desc_cos", "goal_cos", "first_cos", "desc_mention", "goal_mention", "mentions",
            "first_mention", "additive_cue", "is_state", "negated", "is_inroom", "abnormality",
            "state_in_task")

_RELATION_WORDS = {"ontop": "on top of", "inside": "inside", "onfloor": "on the floor",
                   "under": "under", "nextto": "next to", "touching": "touching",
                   "inroom": "in the", "covered": "covered with", "overlaid": "overlaid with",
                   "draped": "draped over", "attached": "attached to", "contains": "containing"}


# ------------------------------------------------------------------------- ground truth

def init_attributes(problem: BddlProblem) -> dict[str, set[str]]:
    """instance -> its ``:init`` atoms as detect's scene-graph backend writes them
    (``burnt``, ``not open``, ``ontop table.n.02_1``), atoms naming the agent left out."""
    agents = {n for n, c in problem.objects.items() if c == "agent.n.01"}
    out: dict[str, set[str]] = {}
    for lit in problem.init:
        atom = lit.atom
        if not atom.args or agents & set(atom.args):
            continue
        pred = atom.predicate if lit.positive else f"not {atom.predicate}"
        out.setdefault(atom.args[0], set()).add(" ".join((pred, *atom.args[1:])))
    return out


def is_inroom(attribute: str) -> bool:
    return attribute.split(" ", 1)[0] == "inroom"


@dataclass(frozen=True)
class ObjectTruth:
    positive: bool  # the object is (part of) the counterfactual twist
    added: bool  # the normal problem lacks the object
    atoms: dict[str, bool]  # attribute -> the normal problem lacks it (inroom: object added)


def ground_truth(counterfactual: BddlProblem, normal: BddlProblem) -> dict[str, ObjectTruth]:
    """Truth of every object of a counterfactual problem against the activity's normal one."""
    cf_attrs, normal_attrs = init_attributes(counterfactual), init_attributes(normal)
    out = {}
    for name in counterfactual.objects:
        added = name not in normal.objects
        atoms = {a: added or (not is_inroom(a) and a not in normal_attrs.get(name, set()))
                 for a in sorted(cf_attrs.get(name, set()))}
        positive = added or any(v for a, v in atoms.items() if not is_inroom(a))
        out[name] = ObjectTruth(positive, added, atoms)
    return out


def row_target(truth: ObjectTruth, attribute: str) -> bool:
    """Training / atom-level target of one attribute row: the normal problem lacks the atom
    (for ``inroom``, lacks the object); an attribute the BDDL does not have (e.g. a
    detector's) counts as new only when the object is."""
    return truth.atoms.get(attribute, truth.added)


# ------------------------------------------------------------------------- metrics

def auroc(labels: Sequence[bool], scores: Sequence[float]) -> float | None:
    """Area under the ROC curve (ties count half); None without both classes."""
    y = np.asarray(labels, dtype=bool)
    s = np.asarray(scores, dtype=float)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    # average ranks of ties
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and sorted_s[j + 1] == sorted_s[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def average_precision(labels: Sequence[bool], scores: Sequence[float]) -> float | None:
    """Mean precision at each positive, ranking by score (ties: all tied items at once,
    as scikit-learn's ``average_precision_score``); None without positives."""
    y = np.asarray(labels, dtype=bool)
    s = np.asarray(scores, dtype=float)
    if y.sum() == 0:
        return None
    order = np.argsort(-s, kind="mergesort")
    y, s = y[order], s[order]
    distinct = np.r_[np.nonzero(np.diff(s))[0], len(s) - 1]  # last index of each tie block
    tp = np.cumsum(y)[distinct]
    precision = tp / (distinct + 1)
    recall_gain = np.diff(np.r_[0, tp]) / y.sum()
    return float(np.sum(precision * recall_gain))


def object_scores(rows: Iterable[tuple[str, str, float | None]]) -> dict[tuple[str, str], float]:
    """(sample_id, object_id) -> max r over its attributes (unscored rows ignored)."""
    out: dict[tuple[str, str], float] = {}
    for sid, oid, r in rows:
        if r is None:
            continue
        key = (sid, oid)
        out[key] = max(out.get(key, 0.0), r)
    return out


# ------------------------------------------------------------------------- task text

def sentences(task: str) -> list[str]:
    parts = re.split(r"(?<=[.!?])\s+|\n+", task or "")
    return [p.strip() for p in parts if p.strip()] or [""]


def _stem(word: str) -> str:
    if len(word) > 4 and word.endswith(("ches", "shes", "xes", "sses")):
        return word[:-2]
    if len(word) > 4 and word.endswith("ies"):
        return word[:-3] + "y"
    if len(word) > 3 and word.endswith("s") and not word.endswith("ss"):
        return word[:-1]
    return word


def _words(text: str) -> set[str]:
    return {_stem(w) for w in re.findall(r"[a-z]+", text.lower().replace("_", " "))}


def attribute_phrase(attribute: str, subject: str = "something") -> str:
    """``not open`` -> "something that is not open"; ``ontop table.n.02_1`` ->
    "something on top of table"."""
    words = attribute.split()
    neg = words[:1] == ["not"]
    words = words[1:] if neg else words
    if not words:
        return subject
    pred = words[0]
    not_ = "not " if neg else ""
    if len(words) == 1:
        return f"{subject} that is {not_}{pred.replace('_', ' ')}"
    other = words[1].split(".n.")[0].replace("_", " ")
    rel = _RELATION_WORDS.get(pred, pred.replace("_", " "))
    if pred == "onfloor":
        return f"{subject} {not_}on the floor"
    return f"{subject} {not_}{rel} {other}"


@dataclass(frozen=True)
class TaskText:
    sentences: tuple[str, ...]
    goal_start: int  # index of the first goal sentence (len(sentences) when none)
    word_sets: tuple[frozenset[str], ...]
    all_words: frozenset[str]


def read_task(task: str, goal_markers: Sequence[str]) -> TaskText:
    ss = sentences(task)
    pattern = re.compile("|".join(rf"\b{re.escape(m)}\b" for m in goal_markers), re.I) \
        if goal_markers else None
    goal = next((i for i, s in enumerate(ss) if i > 0 and pattern and pattern.search(s)), len(ss))
    ws = tuple(frozenset(_words(s)) for s in ss)
    return TaskText(tuple(ss), goal, ws, frozenset().union(*ws))


# ------------------------------------------------------------------------- features

@dataclass(frozen=True)
class FeatureConfig:
    goal_markers: tuple[str, ...]
    additive_cues: tuple[str, ...]
    abnormal_anchors: tuple[str, ...]
    normal_anchors: tuple[str, ...]


def features(items: Sequence[tuple[str, str, str]], embedder, cfg: FeatureConfig,
             progress: bool = False) -> np.ndarray:
    """(len(items), len(FEATURES)) for (label, attribute, task) triples."""
    from tqdm import tqdm

    n = len(items)
    out = np.zeros((n, len(FEATURES)), dtype=np.float64)
    if n == 0:
        return out
    tasks = sorted({t for _, _, t in items})
    read = {t: read_task(t, cfg.goal_markers) for t in tasks}
    all_sentences = sorted({s for t in tasks for s in read[t].sentences})
    sent_index = {s: i for i, s in enumerate(all_sentences)}
    labels = sorted({lab for lab, _, _ in items})
    label_index = {lab: i for i, lab in enumerate(labels)}
    attrs = sorted({a for _, a, _ in items})
    attr_index = {a: i for i, a in enumerate(attrs)}

    # float64 cosines: float32 products differ in their last bits between CPU kernel
    # families, and r is rounded to 6 decimals
    sent_vecs, label_vecs, attr_vecs, abn, nor = (embedder.encode(t).astype(np.float64) for t in (
        all_sentences, labels, [attribute_phrase(a) for a in attrs], list(cfg.abnormal_anchors),
        list(cfg.normal_anchors)))
    abnormality = (attr_vecs @ abn.T).max(axis=1) - (attr_vecs @ nor.T).max(axis=1)
    cue_words = {_stem(w) for c in cfg.additive_cues for w in c.lower().split()}
    label_words = {lab: frozenset(_words(lab)) for lab in labels}

    # Attribute-level features, once per distinct attribute.
    attr_feats = np.zeros((len(attrs), 4))
    attr_state_word: list[str | None] = []
    for k, attribute in enumerate(attrs):
        words = attribute.split()
        neg = words[:1] == ["not"]
        core = words[1:] if neg else words
        state = len(core) == 1
        attr_feats[k] = (float(state), float(neg), float(core[:1] == ["inroom"]), abnormality[k])
        attr_state_word.append(_stem(core[0].split("_")[0]) if state else None)

    # Object-level features, once per distinct (label, task); cosines one matmul per task.
    pairs_by_task: dict[str, list[str]] = {}
    for label, _, task in items:
        pairs_by_task.setdefault(task, []).append(label)
    pair_feats: dict[tuple[str, str], np.ndarray] = {}
    for task in tqdm(sorted(pairs_by_task), desc="counterfactual[features]", unit="task",
                     disable=not progress):
        tt = read[task]
        task_labels = sorted(set(pairs_by_task[task]))
        cos_all = sent_vecs[[sent_index[s] for s in tt.sentences]] @ \
            label_vecs[[label_index[lab] for lab in task_labels]].T
        g = tt.goal_start
        n_sent = len(tt.sentences)
        desc_max = (cos_all[:g] if g > 0 else cos_all[:1]).max(axis=0)
        goal_max = cos_all[g:].max(axis=0) if g < n_sent else np.zeros(len(task_labels))
        for j, label in enumerate(task_labels):
            lw = label_words[label]
            named = [k for k, ws in enumerate(tt.word_sets) if lw and lw <= ws] or \
                    [k for k, ws in enumerate(tt.word_sets) if lw & ws and len(lw) > 1]
            desc_named = [k for k in named if k < g]
            cue = any(cue_words & tt.word_sets[k] for k in desc_named)
            pair_feats[(label, task)] = np.array([
                desc_max[j], goal_max[j], cos_all[0, j],
                float(bool(desc_named)), float(any(k >= g for k in named)),
                len(named) / n_sent, named[0] / n_sent if named else 1.0, float(cue)])

    for i, (label, attribute, task) in enumerate(items):
        k = attr_index[attribute]
        out[i, :8] = pair_feats[(label, task)]
        out[i, 8:12] = attr_feats[k]
        word = attr_state_word[k]
        out[i, 12] = float(word is not None and word in read[task].all_words)
    return out


class LogisticScorer:
    """Standardised features -> logistic regression -> r in [0, 1]; fitted on train only."""

    def __init__(self, c: float = 1.0):
        self.c = c
        self.model = None

    def fit(self, x: np.ndarray, y: Sequence[bool]) -> LogisticScorer:
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        self.model = make_pipeline(StandardScaler(),
                                   LogisticRegression(C=self.c, max_iter=5000))
        self.model.fit(x, np.asarray(y, dtype=int))
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        if len(x) == 0:
            return np.zeros(0)
        return self.model.predict_proba(x)[:, 1]

    def coefficients(self) -> dict[str, float]:
        lr = self.model[-1]
        return {f: round(float(w), 4) for f, w in zip(FEATURES, lr.coef_[0])}


def predicate_key(attribute: str) -> str:
    words = attribute.split()
    return " ".join(words[:2]) if words[:1] == ["not"] else (words[0] if words else "")


class PredicatePrior:
    """Baseline: r = P(positive | predicate) on the train rows (Laplace-smoothed)."""

    def fit(self, attributes: Sequence[str], y: Sequence[bool]) -> PredicatePrior:
        pos: dict[str, int] = {}
        tot: dict[str, int] = {}
        for a, t in zip(attributes, y):
            k = predicate_key(a)
            tot[k] = tot.get(k, 0) + 1
            pos[k] = pos.get(k, 0) + int(bool(t))
        self.base = (sum(pos.values()) + 1) / (sum(tot.values()) + 2)
        self.table = {k: (pos[k] + self.base) / (tot[k] + 1) for k in tot}
        return self

    def predict(self, attributes: Sequence[str]) -> np.ndarray:
        return np.array([self.table.get(predicate_key(a), self.base) for a in attributes])


def task_cosine(items: Sequence[tuple[str, str, str]], embedder) -> np.ndarray:
    """Baseline: the label's best cosine to a sentence of the task description."""
    if not items:
        return np.zeros(0)
    tasks = sorted({t for _, _, t in items})
    all_sentences = sorted({s for t in tasks for s in sentences(t)})
    index = {s: i for i, s in enumerate(all_sentences)}
    sv = embedder.encode(all_sentences).astype(np.float64)
    labels = sorted({lab for lab, _, _ in items})
    lv = dict(zip(labels, embedder.encode(labels).astype(np.float64)))
    cache: dict[tuple[str, str], float] = {}
    out = np.zeros(len(items))
    for i, (lab, _, task) in enumerate(items):
        if (lab, task) not in cache:
            cache[(lab, task)] = float((sv[[index[s] for s in sentences(task)]] @ lv[lab]).max())
        out[i] = cache[(lab, task)]
    return out
