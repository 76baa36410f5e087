"""The ``tiny`` planner: a small pointer-decoder transformer that learns on a CPU in minutes.

What has to transfer to activities never seen in training is the mapping from task text and
scene objects to action/object sequences, not the object vocabulary of the training scenes.
So the planner writes a plan as tokens from two sets only:

- the canonical verbs of the verb table (``gala_core.data.plans.VERB_TABLE``) and end-of-plan;
- *mentions* of the scene as perceived: each object label (``cookie``), each instance of a label
  with several (``basket_1`` .. ``basket_4``, in detection order), the rooms and floors G_k names.

A step is ``verb arg [arg]``; the grammar mask allows one or two arguments after a verb and
nothing else, so every generated plan parses and only names objects of the scene (constrained,
copy-style decoding). Verb logits come from a linear head; mention logits are a pointer: the dot
product of the decoder state with each mention's encoding.

Inputs. The task text is encoded token by token by the frozen all-MiniLM-L6-v2 (the project's
offline model, the only weights used). Each mention is the sum of projections of its label
embedding, its instance index and kind, and, with ``sft.knowledge`` set, what G_k says about it:
the embedding of its attributes (``stained``, ``inside cabinet``), of its area's label, and the
share of its attributes flagged counterfactual, 0/1 features of its states and relation kinds
(:data:`STATE_WORDS`, :data:`RELATION_WORDS`: frozen, stained, not open, ontop, inside, ...)
and one message-passing step along G_k's support relation (a thing hears what it stands on or
in, a place hears the mean of what it holds). ``sft.knowledge: none`` zeroes all of those, so
the two rows of the paper's ablation differ only in G_k. From the task text alone, each mention
also carries the order in which the text names it (:func:`task_ranks`). A two-layer encoder
lets the task tokens and the mentions attend to each other; a two-layer causal decoder with
cross-attention to that memory writes the plan. The pointer also sees each mention's *pointer
state* (:func:`pointer_state`): how often the plan already named it, whether it is (on / in)
the place the agent last walked to or opened, and whether it holds a named thing not yet moved
(the last two from G_k's relations, so again 0 without knowledge).

Targets. Gold arguments are free text (``table_with_cookies``, ``basket1``); each is mapped to a
mention by :func:`map_argument`: exact text, index suffix, head of a relational reference, then
the nearest label embedding. The share of each route is reported by the finetune stage.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import nn

from gala_core.data.bddl import category_label
from gala_core.data.plans import VERB_TABLE, parse_step
from gala_core.planning.records import KnowledgeObject, parse_knowledge

VERBS: tuple[str, ...] = tuple(VERB_TABLE)
EOS = 0
N_VERB_TOKENS = 1 + len(VERBS)  # EOS + verbs; mention j is token N_VERB_TOKENS + j
KIND_OBJECT, KIND_ROOM, KIND_SUPPORT = 0, 1, 2
# grammar states: what the next token may be
NEED_VERB, NEED_ARG1, ARG2_OR_VERB, AFTER_ARG2 = 0, 1, 2, 3

_INDEX_RE = re.compile(r"^(?P<base>.*?[a-z])_?(?P<k>\d+)$")
_REL_RE = re.compile(r"^(?P<head>.+?)_(?:on_top_of|next_to|ontop|inside|into|in|on|from|at|"
                     r"under|near|by|beside|with|of|containing)_(?P<other>.+)$")
_INSTANCE_RE = re.compile(r"^.+\.n\.\d+_\d+$")
#: G_k states and relation kinds read as explicit 0/1 features of a mention (with knowledge):
#: what blocks a usual step (frozen, stained, closed) and where a thing is
STATE_WORDS = ("frozen", "stained", "dusty", "burnt", "not open", "open", "toggled_on",
               "cooked", "sliced", "soaked")
RELATION_WORDS = ("ontop", "inside", "onfloor", "inroom", "nextto", "under")
N_FLAGS = len(STATE_WORDS) + len(RELATION_WORDS)


@dataclass(kw_only=True)
class TinyConfig:
    """Architecture and input sizes of the tiny planner (``finetune.tiny`` in params)."""

    d_model: int
    heads: int
    encoder_layers: int
    decoder_layers: int
    dropout: float
    ffn_mult: int  # the encoder's and decoder's feed-forward width, in multiples of d_model
    text_dim: int = 384
    max_task_tokens: int
    max_mentions: int
    max_target_tokens: int
    max_index: int = 16
    # not a parameter either: the width of the records' TriCL features (projected w_i and d_j;
    # tricl.planner_dim), 0 when they carry none (sft.knowledge none / hypergraph)
    tricl_dim: int = 0
    text_encoder: str  # minilm | hashed (no model: bag of hashed character trigrams)
    # how the TriCL block (tricl_block columns) is scaled before it joins the text features in
    # mention_proj (TRICL_NORMS): none | standardise (per column, with statistics fitted on the
    # training mentions: TinyPlanner.fit_tricl_scale) | layernorm (its own LayerNorm)
    tricl_norm: str

    @classmethod
    def from_params(cls, cfg: dict) -> "TinyConfig":
        from gala_core.config import params_from

        return params_from(cls, cfg, "finetune.tiny")


# ------------------------------------------------------------------------------------ mentions


@dataclass
class Mention:
    text: str  # what the plan writes: cookie, basket_2, kitchen
    words: str  # what is embedded: "cookie", "basket", "kitchen"
    index: int  # 0 for a label / room, k for the k-th instance of a label
    kind: int
    knowledge: str = ""  # G_k attributes, readable ("on top of table; stained")
    area: str = ""
    counterfactual: float = 0.0
    object_ids: list[str] = field(default_factory=list)
    flags: list[float] = field(default_factory=list)  # STATE_WORDS / RELATION_WORDS present
    support: str = ""  # text of the mention this one stands on / in (G_k relation), "" if none


@lru_cache(maxsize=1 << 16)
def _readable_attribute(attr: str) -> str:
    """``ontop table.n.02_1`` -> ``on top of table`` (a pure function of the string, cached:
    ALFRED's train mentions read ~144,000 attributes, a few hundred distinct)."""
    words = []
    for w in attr.split():
        words.append(category_label(w.rsplit("_", 1)[0]) if _INSTANCE_RE.match(w) else w)
    text = " ".join(words)
    return text.replace("ontop", "on top of").replace("onfloor", "on floor").replace(
        "inroom", "in room").replace("nextto", "next to").replace("_", " ")


def scene_mentions(object_ids: list[str], object_labels: list[str], knowledge_xml: str,
                   use_knowledge: bool, max_mentions: int = 128) -> tuple[list[Mention], str | None]:
    """The mentions a plan may name, from the perceived objects and (optionally) G_k."""
    kobjs, problem = parse_knowledge(knowledge_xml) if use_knowledge else ([], None)
    by_id: dict[str, KnowledgeObject] = {k.object_id: k for k in kobjs}
    groups: dict[str, list[str]] = {}
    for oid, label in zip(object_ids, object_labels):
        groups.setdefault(label.strip().lower(), []).append(oid)
    mentions: list[Mention] = []

    def knowledge_of(ids: list[str]) -> tuple[str, str, float, list[float], str]:
        attrs, flags, areas = [], [], []
        present: set[str] = set()
        support = ""
        for oid in ids:
            k = by_id.get(oid)
            if k is None:
                continue
            for a, f in zip(k.attributes, k.counterfactual):
                text = _readable_attribute(a)
                if text not in attrs:
                    attrs.append(text)
                    flags.append(f)
                words = " ".join(a.split())
                present.add(words if words in STATE_WORDS else words.split(" ")[0])
                head, _, rest = words.partition(" ")
                if head in ("ontop", "inside", "onfloor", "nextto", "under") and rest \
                        and not support:
                    support = rest
            if k.area and k.area not in areas:
                areas.append(k.area)
        cf = _mean_of_flags(flags)
        bits = [float(w in present) for w in STATE_WORDS + RELATION_WORDS] if ids and any(
            i in by_id for i in ids) else []
        return ("; ".join(attrs[:8]), " ".join(areas[:2]).replace("_", " "), cf, bits,
                _support_text(support))

    for label, ids in groups.items():
        base = "_".join(label.split())
        know, area, cf, bits, sup = knowledge_of(ids)
        mentions.append(Mention(base, label, 0, KIND_OBJECT, know, area, cf, list(ids), bits,
                                sup))
        if len(ids) > 1:
            for k, oid in enumerate(ids, 1):
                know, area, cf, bits, sup = knowledge_of([oid])
                mentions.append(Mention(f"{base}_{k}", label, k, KIND_OBJECT, know, area, cf,
                                        [oid], bits, sup))
    present = {m.text for m in mentions}
    extra: list[tuple[str, int]] = []
    for k in kobjs:  # rooms and supports G_k names (inroom kitchen, onfloor floor.n.01_1)
        for a in k.attributes:
            parts = a.split()
            if len(parts) != 2:
                continue
            if parts[0] == "inroom":
                extra.append((parts[1], KIND_ROOM))
            elif _INSTANCE_RE.match(parts[1]) and parts[1] not in by_id:
                extra.append(("_".join(category_label(parts[1].rsplit("_", 1)[0]).split()),
                              KIND_SUPPORT))
    for text, kind in extra + [("floor", KIND_SUPPORT)]:
        if text not in present:
            present.add(text)
            mentions.append(Mention(text, text.replace("_", " "), 0, kind))
    for room in [m.text for m in mentions if m.kind == KIND_ROOM]:
        text = f"{room}_floor"
        if text not in present:
            present.add(text)
            mentions.append(Mention(text, text.replace("_", " "), 0, KIND_SUPPORT))
    return mentions[:max_mentions], problem


def _mean_of_flags(flags: list) -> float:
    """``float(np.mean(flags))`` (0.0 for none) of G_k's counterfactual flags. For booleans the
    count over the length: numpy's float64 sum of 0 / 1 is that exact count, and both divide
    two exact doubles once, correctly rounded, so the same float; other values go to np.mean."""
    if not flags:
        return 0.0
    if all(type(f) is bool for f in flags):
        return sum(flags) / len(flags)
    return float(np.mean(flags))


def _support_text(rest: str) -> str:
    """Mention text of a relation's other end: ``countertop.n.01_1`` or ``countertop`` ->
    ``countertop``; a room or floor keeps its name."""
    word = rest.split()[0] if rest.split() else ""
    if _INSTANCE_RE.match(word):
        word = category_label(word.rsplit("_", 1)[0])
    return "_".join(word.replace("_", " ").split())


_WORD_RE = re.compile(r"[a-z]+")


def _stem(word: str) -> str:
    return word[:-2] if word.endswith("ies") else word[:-1] if word.endswith("s") and \
        not word.endswith("ss") else word


def task_ranks(task: str, mentions: list[Mention], max_rank: int = 8) -> list[int]:
    """Per mention, 1 + the order in which the task text first names its label's head word
    (``electric refrigerator`` is named by "refrigerator", ``mug`` by "mugs"), 0 when the text
    does not name it. Read from the text alone (no G_k), so both ablation rows have it: it
    lets the pointer learn "the things the task names, in the order it names them", which
    transfers to labels never seen in training."""
    words = [_stem(w) for w in _WORD_RE.findall((task or "").split("\n")[0].lower())]
    first: dict[str, int] = {}
    for i, w in enumerate(words):
        first.setdefault(w, i)
    heads = [(_stem(m.words.split()[-1]) if m.words.split() else "") for m in mentions]
    positions = sorted({first[h] for h, m in zip(heads, mentions)
                        if h in first and m.kind == KIND_OBJECT})
    rank = {pos: r for r, pos in enumerate(positions, 1)}
    return [min(max_rank, rank[first[h]]) if h in first and m.kind == KIND_OBJECT else 0
            for h, m in zip(heads, mentions)]


def support_indices(mentions: list[Mention]) -> list[int]:
    """Per mention, the index of the mention it stands on or in (-1: none or unknown)."""
    first: dict[str, int] = {}
    for i, m in enumerate(mentions):
        first.setdefault(m.text, i)
    return [first.get(m.support, -1) if m.support and first.get(m.support, -1) != i else -1
            for i, m in enumerate(mentions)]


def map_argument(arg: str, mentions: list[Mention], embed) -> tuple[int, str]:
    """(mention index, route) for a free-text gold argument; routes are counted in summaries."""
    text = "_".join(arg.strip().lower().replace("-", "_").split())
    index = {m.text: i for i, m in enumerate(mentions)}
    if text in index:
        return index[text], "exact"
    m = _INDEX_RE.match(text)
    if m and f"{m.group('base').rstrip('_')}_{m.group('k')}" in index:
        return index[f"{m.group('base').rstrip('_')}_{m.group('k')}"], "index"
    if m and m.group("base").rstrip("_") in index:
        return index[m.group("base").rstrip("_")], "index"
    r = _REL_RE.match(text)
    if r and r.group("head") in index:
        return index[r.group("head")], "head"
    if text.endswith("s") and text[:-1] in index:
        return index[text[:-1]], "plural"
    vecs = embed([text.replace("_", " ")] + [mm.text.replace("_", " ") for mm in mentions])
    sims = vecs[1:] @ vecs[0]
    return int(np.argmax(sims)), "embedding"


def encode_plan(plan: list[str], mentions: list[Mention], embed, max_tokens: int
                ) -> tuple[list[int], dict[str, int], bool]:
    """Target token ids (ending in EOS), argument-route counts, and whether it was truncated."""
    verb_id = {v: 1 + i for i, v in enumerate(VERBS)}
    tokens: list[int] = []
    routes: dict[str, int] = {}
    for raw in plan:
        step = parse_step(raw)
        if not step.known or step.verb not in verb_id or not step.args:
            routes["dropped_step"] = routes.get("dropped_step", 0) + 1
            continue
        ids = [verb_id[step.verb]]
        for arg in step.args[:2]:
            j, route = map_argument(arg, mentions, embed)
            routes[route] = routes.get(route, 0) + 1
            ids.append(N_VERB_TOKENS + j)
        tokens.extend(ids)
    truncated = len(tokens) + 1 > max_tokens
    if truncated:  # cut at a step boundary
        tokens = tokens[:max_tokens - 1]
        last_verb = max((i for i, t in enumerate(tokens) if 0 < t < N_VERB_TOKENS), default=0)
        if len(tokens) - last_verb < 2:
            tokens = tokens[:last_verb]
    return tokens + [EOS], routes, truncated


def decode_tokens(tokens: list[int], mentions: list[Mention]) -> list[str]:
    """Plan steps ``verb(arg, arg)`` from generated token ids (stops at EOS)."""
    steps: list[str] = []
    verb, args = None, []
    for t in tokens:
        if t == EOS:
            break
        if t < N_VERB_TOKENS:
            if verb:
                steps.append(f"{verb}({', '.join(args)})")
            verb, args = VERBS[t - 1], []
        elif t - N_VERB_TOKENS < len(mentions):
            args.append(mentions[t - N_VERB_TOKENS].text)
    if verb:
        steps.append(f"{verb}({', '.join(args)})")
    return steps


# ------------------------------------------------------------------------------- text features


class HashedText:
    """A model-free text encoder: L2-normalised bags of hashed character trigrams.

    For tests and quick runs; ``minilm`` is the default. Deterministic across processes.
    """

    def __init__(self, dim: int = 384):
        self.dim = dim

    def _vec(self, text: str) -> np.ndarray:
        v = np.zeros(self.dim, dtype=np.float32)
        t = f"  {text.lower()}  "
        for i in range(len(t) - 2):
            h = int.from_bytes(hashlib.blake2b(t[i:i + 3].encode(), digest_size=4).digest(),
                               "little")
            v[h % self.dim] += 1.0
        n = np.linalg.norm(v)
        return v / n if n else v

    def encode(self, texts: list[str]) -> np.ndarray:
        return np.stack([self._vec(t) for t in texts]) if texts else \
            np.zeros((0, self.dim), np.float32)

    def token_states(self, texts: list[str], max_tokens: int) -> list[np.ndarray]:
        out = []
        for text in texts:
            words = re.findall(r"\w+|[^\w\s]", text.lower())[:max_tokens] or [""]
            out.append(self.encode(words))
        return out


class MiniLMText:
    """all-MiniLM-L6-v2 (frozen): sentence embeddings and per-token last hidden states.

    The token states come from the model's BERT loaded with transformers alone
    (:func:`load_bert`), not through sentence-transformers, whose import alone took ~2 s of a
    cold featurise: the same checkpoint, config, tokenizer settings and float64 weights as the
    embedder's ``SentenceTransformer[0]``, so the same bytes (a test compares them). Sentence
    embeddings (:meth:`encode`) are the shared embedder's: from its store, and only a text
    missing there loads sentence-transformers; when that has happened before the token states
    are first asked for, they run on the embedder's BERT (no second copy in memory).
    """

    def __init__(self):
        from gala_core.embeddings import shared_embedder

        self.embedder = shared_embedder()
        self._bert = None

    @property
    def bert(self):
        """(tokenizer, BertModel) in :data:`embeddings.COMPUTE_DTYPE`, loaded on first use."""
        if self._bert is None:
            st = self.embedder._model  # the embedder's, when a text it lacked loaded it already
            self._bert = ((st.tokenizer, st[0].auto_model) if st is not None
                          else load_bert(self.embedder.model_dir))
        return self._bert

    @property
    def dim(self) -> int:
        return int(self.bert[1].config.hidden_size)

    def encode(self, texts: list[str]) -> np.ndarray:
        return self.embedder.encode(texts)

    @torch.no_grad()
    def token_states(self, texts: list[str], max_tokens: int) -> list[np.ndarray]:
        """Last hidden states (tokens, 384) of each text, one array per text (a repeated text
        shares its array).

        Each distinct text is encoded once, in batches of similar length: task texts repeat
        (every instance of an activity and scene in a generated household or ActPlan-1K shares
        one) and ALFRED's are 4 to 26 tokens, so batches in record order were 60 % padding.
        A text's states do not depend on the other texts of its batch (their padding is
        masked), as long as the batch's matrix has enough token rows to keep MKL's sgemm on
        its usual summation path (``MIN_WORKING_ROWS``; a short last batch gets a filler
        text), so the arrays are the ones batches in record order gave (a test holds it).

        Runs on the process's torch threads (``finetune.num_threads``), not the embedder's 1:
        each state is the same bytes on 1 and 2 threads (measured on 1,500 ALFRED train tasks;
        a test holds it), and on ALFRED's 2,388 distinct tasks 2 threads halve the ~17 s.
        """
        tok, bert = self.bert
        distinct = list(dict.fromkeys(texts))
        encoded = tok(distinct, truncation=True, max_length=max_tokens)  # tokenised once
        lengths = [len(ids) for ids in encoded["input_ids"]]
        order = sorted(range(len(distinct)), key=lambda i: (lengths[i], i))
        states: dict[str, np.ndarray] = {}
        for i in range(0, len(order), 32):
            chunk = order[i:i + 32]
            # a batch of a few short texts: the longest text pads it to enough token rows
            filler = ([order[-1]] if len(chunk) * lengths[chunk[-1]] < MIN_WORKING_ROWS
                      else [])
            batch = tok.pad({k: [v[j] for j in chunk + filler] for k, v in encoded.items()},
                            return_tensors="pt")
            hidden = bert(**batch).last_hidden_state
            for j, h, m in zip(chunk, hidden, batch["attention_mask"]):
                states[distinct[j]] = h[m.bool()].numpy().astype(np.float32)
        return [states[t] for t in texts]


def load_bert(model_dir: str):
    """The tokenizer and BERT of a sentence-transformers folder (its module 0, at the folder's
    root), as ``SentenceTransformer(model_dir)[0]`` loads them, in
    :data:`embeddings.COMPUTE_DTYPE` and eval mode, without importing sentence-transformers.

    As sentence-transformers does: the config with ``use_cache`` off, the model from it, the
    tokenizer with ``model_max_length`` the folder's ``max_seq_length``
    (``sentence_bert_config.json``; token_states truncates at its own ``max_tokens`` anyway).
    """
    from transformers import AutoConfig, AutoModel, AutoTokenizer

    from gala_core.embeddings import COMPUTE_DTYPE

    root = Path(model_dir)
    modules = json.loads((root / "modules.json").read_text())
    if not modules or modules[0].get("path", "") != "" or not modules[0].get(
            "type", "").endswith("models.Transformer"):
        from gala_core.errors import ConfigError

        raise ConfigError(f"{model_dir}: module 0 is not a Transformer at the folder's root",
                          path=str(root / "modules.json"))
    st_config = root / "sentence_bert_config.json"
    max_len = json.loads(st_config.read_text()).get("max_seq_length") if st_config.exists() \
        else None
    config = AutoConfig.from_pretrained(model_dir)
    if hasattr(config, "use_cache"):
        config.use_cache = False
    model = AutoModel.from_pretrained(model_dir, config=config)
    tok = AutoTokenizer.from_pretrained(model_dir, **(
        {"model_max_length": max_len} if max_len is not None else {}))
    return tok, model.to(getattr(torch, COMPUTE_DTYPE)).eval()


def text_encoder(name: str):
    if name == "minilm":
        return MiniLMText()
    if name == "hashed":
        return HashedText()
    from gala_core.errors import ConfigError

    raise ConfigError(f"finetune.tiny.text_encoder must be minilm or hashed, got {name!r}",
                      path="params.yaml")


@dataclass
class Example:
    """One featurised SFT record."""

    sample_id: str
    task: np.ndarray  # (T, text_dim)
    mention_feats: np.ndarray  # (M, 3 * text_dim + 2 + N_FLAGS + tricl_block(cfg))
    mention_index: np.ndarray  # (M,)
    mention_kind: np.ndarray  # (M,)
    mention_support: np.ndarray  # (M,) index of the supporting mention, -1 for none
    mention_rank: np.ndarray  # (M,) task_ranks: order the task text names it in, 0 if not
    mentions: list[Mention]
    target: list[int]
    routes: dict[str, int]
    truncated: bool
    problems: list[str]
    # teacher forcing, from the target alone (computed once, not every step): the grammar
    # state each target token is chosen in (T,) and the pointer codes before it (T, M)
    target_states: np.ndarray | None = None
    pointer_codes: np.ndarray | None = None
    # (M, 3) which text each mention's label / knowledge / area columns embed: an id shared by
    # every example of one featurise call (-1: none, zeros), so a batch projects each distinct
    # text once (:func:`collate`, :meth:`TinyPlanner._project_mentions`)
    mention_texts: np.ndarray | None = None


def tricl_width(records: list[dict]) -> int:
    """The width of the records' projected TriCL vectors (0: they carry none)."""
    for r in records:
        for vec in r.get("tricl_node") or []:
            if vec:
                return len(vec)
    return 0


TRICL_NORMS = ("none", "standardise", "layernorm")


def tricl_block(cfg: TinyConfig) -> int:
    """Mention-feature columns of TriCL's outputs: projected w_i, its area's d_j, D's
    membership confidence, the share of its objects D places elsewhere, and whether any of its
    objects has a TriCL node."""
    return 2 * cfg.tricl_dim + 3 if cfg.tricl_dim else 0


def _tricl_features(record: dict, mentions: list[Mention], cfg: TinyConfig) -> np.ndarray:
    """(M, tricl_block) TriCL features of each mention: the mean over its objects that TriCL
    has a node of; zeros for the others (rooms, supports, fixtures).

    Mentions of one such object (most) are written together: their node and area vectors
    stacked in float64 plus 0.0 (np.mean's sum from 0 turns a -0.0 into 0.0; the mean of one
    is the value itself), rounded to float32 by the assignment, as one mention at a time did.
    """
    out = np.zeros((len(mentions), tricl_block(cfg)), np.float32)
    if not cfg.tricl_dim:
        return out
    at = {oid: k for k, oid in enumerate(record["object_ids"] or [])}
    node, area = record.get("tricl_node") or [], record.get("tricl_area") or []
    own, other = record.get("tricl_membership") or [], record.get("tricl_preferred") or []
    k_dim = cfg.tricl_dim
    single_rows, single_ks = [], []
    for row, m in enumerate(mentions):
        ks = [at[o] for o in m.object_ids if o in at and at[o] < len(node) and node[at[o]]]
        if not ks:
            continue
        if len(ks) == 1:
            single_rows.append(row)
            single_ks.append(ks[0])
            continue
        _several_objects_tricl(out, row, ks, node, area, own, other, k_dim)
    if single_rows:
        _single_object_tricl(out, single_rows, single_ks, node, area, own, other, k_dim)
    return out


def _several_objects_tricl(out: np.ndarray, row: int, ks: list[int], node: list, area: list,
                           own: list, other: list, k_dim: int) -> None:
    """Write the TriCL block of mention ``row``, of several objects (``ks``): their mean."""
    out[row, :k_dim] = np.mean([node[k] for k in ks], axis=0)
    out[row, k_dim:2 * k_dim] = np.mean([area[k] for k in ks if area[k]] or
                                        [[0.0] * k_dim], axis=0)
    out[row, 2 * k_dim] = float(np.mean([own[k] or 0.0 for k in ks]))
    out[row, 2 * k_dim + 1] = float(np.mean([other[k] is not None for k in ks]))
    out[row, 2 * k_dim + 2] = 1.0


def _single_object_tricl(out: np.ndarray, rows: list[int], ks: list[int], node: list,
                         area: list, own: list, other: list, k_dim: int) -> None:
    """Write the TriCL block of the mentions ``rows`` of one object each (``ks``) into ``out``."""
    out[rows, :k_dim] = np.array([node[k] for k in ks], np.float64) + 0.0
    with_area = [(row, k) for row, k in zip(rows, ks) if area[k]]
    if with_area:
        out[[row for row, _ in with_area], k_dim:2 * k_dim] = np.array(
            [area[k] for _, k in with_area], np.float64) + 0.0
    out[rows, 2 * k_dim] = np.array([own[k] or 0.0 for k in ks], np.float64)
    out[rows, 2 * k_dim + 1] = [float(other[k] is not None) for k in ks]
    out[rows, 2 * k_dim + 2] = 1.0


def _mention_text_features(table: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """(M, 3 * dim) each mention's label, knowledge and area vectors side by side: rows
    ``ids + 1`` of ``table`` (row 0 zeros, for an id of -1), copied, so the same values as
    concatenating the vectors one mention at a time."""
    rows = table[ids + 1]  # (M, 3, dim)
    return rows.reshape(len(ids), -1)


def _mention_scalars(ms: list[Mention], cfg: TinyConfig) -> np.ndarray:
    """(M, 2 + N_FLAGS) float32: each mention's counterfactual share, whether it has knowledge,
    and its state / relation flags (zeros when it has none), each value rounded to float32 as
    ``np.array(..., np.float32)`` of one mention's values rounds it."""
    out = np.zeros((len(ms), 2 + N_FLAGS), np.float32)
    out[:, :2] = np.array([[m.counterfactual, float(bool(m.knowledge))] for m in ms],
                          np.float32).reshape(-1, 2)
    flagged = [i for i, m in enumerate(ms) if m.flags]
    if flagged:
        out[flagged, 2:] = np.array([ms[i].flags for i in flagged], np.float32)
    return out


def featurise(records: list[dict], cfg: TinyConfig, encoder, with_targets: bool = True,
              progress: bool = False) -> list[Example]:
    """SFT rows -> examples: task token states, mention features and (optionally) targets."""
    from tqdm import tqdm

    tasks = encoder.token_states([r["task"] or "" for r in records], cfg.max_task_tokens)
    all_mentions = []
    texts: set[str] = set()
    for r in records:
        use = r["knowledge"] != "none"
        ms, problem = scene_mentions(r["object_ids"], r["object_labels"], r["knowledge_xml"],
                                     use, cfg.max_mentions)
        all_mentions.append((ms, problem))
        for m in ms:
            texts.update(t for t in (m.words, m.knowledge, m.area) if t)
    texts_sorted = sorted(texts)
    vec_of = dict(zip(texts_sorted, encoder.encode(texts_sorted)))
    text_id = {t: k for k, t in enumerate(texts_sorted)}
    zero = np.zeros(cfg.text_dim, np.float32)

    def embed(strings: list[str]) -> np.ndarray:
        missing = sorted({s for s in strings if s not in vec_of})
        if missing:
            vec_of.update(zip(missing, encoder.encode(missing)))
        return np.stack([vec_of[s] for s in strings])

    # row 0 zeros (a mention without that text), then the texts in text_id order
    table = np.concatenate([zero[None], *(vec_of[t][None] for t in texts_sorted)])

    examples = []
    for r, task, (ms, problem) in tqdm(list(zip(records, tasks, all_mentions)), desc="featurise",
                                       unit="record", disable=not progress):
        ids = np.array([[text_id[t] if t else -1 for t in (m.words, m.knowledge, m.area)]
                        for m in ms], np.int64).reshape(-1, 3)
        feats = np.concatenate([_mention_text_features(table, ids), _mention_scalars(ms, cfg),
                                _tricl_features(r, ms, cfg)], axis=1)
        target, routes, truncated = ([], {}, False)
        if with_targets:
            target, routes, truncated = encode_plan(list(r["target_plan"]), ms, embed,
                                                    cfg.max_target_tokens)
        examples.append(Example(r["sample_id"], task, feats,
                                np.array([min(m.index, cfg.max_index) for m in ms]),
                                np.array([m.kind for m in ms]), np.array(support_indices(ms)),
                                np.array(task_ranks(r["task"], ms)), ms, target, routes,
                                truncated,
                                [problem] if problem else [],
                                mention_texts=ids))
    if with_targets:
        teacher_forcing(examples)
    return examples


def teacher_forcing(examples: list[Example], batch_size: int = 64) -> None:
    """Set each example's ``target_states`` and ``pointer_codes``: what :meth:`TinyPlanner.
    logits` derives from the previous target tokens, computed once per example (batched) with
    the same functions instead of at every training step."""
    for i in range(0, len(examples), batch_size):
        chunk = examples[i:i + batch_size]
        batch = collate(chunk)
        target = batch["target"]
        prev = torch.cat([torch.full((len(chunk), 1), -1, dtype=torch.long),
                          target[:, :-1].clamp(min=0)], dim=1)
        states = states_after(grammar_states(prev), prev)
        codes = pointer_state(prev, batch, batch["mention_mask"].shape[1])
        for k, e in enumerate(chunk):
            n, m = len(e.target), len(e.mentions)
            e.target_states = states[k, :n].numpy().astype(np.int8)
            e.pointer_codes = codes[k, :n, :m].numpy().astype(np.int8)


def collate(examples: list[Example]) -> dict[str, torch.Tensor]:
    """Pad a batch; ``target`` is -100 past each plan's EOS.

    Padded in numpy (a slice assignment per example is cheaper than torch's masked writes at
    these sizes), one tensor per array at the end. With ``mention_texts`` set, also
    ``mention_texts`` (U, text_dim): the batch's distinct texts, row 0 zeros; and
    ``mention_text_index`` (B, M, 3): each mention's label / knowledge / area row in it (0 for
    padding).
    """
    b = len(examples)
    t_len = max(len(e.task) for e in examples)
    m_len = max(len(e.mentions) for e in examples)
    y_len = max(1, max(len(e.target) for e in examples))
    task = np.zeros((b, t_len, examples[0].task.shape[1]), np.float32)
    task_mask = np.zeros((b, t_len), bool)
    feats = np.zeros((b, m_len, examples[0].mention_feats.shape[1]), np.float32)
    mention_mask = np.zeros((b, m_len), bool)
    index, kind, rank = (np.zeros((b, m_len), np.int64) for _ in range(3))
    support = np.full((b, m_len), -1, np.int64)
    target = np.full((b, y_len), -100, np.int64)
    for i, e in enumerate(examples):
        task[i, :len(e.task)] = e.task
        task_mask[i, :len(e.task)] = True
        n = len(e.mentions)
        feats[i, :n] = e.mention_feats
        mention_mask[i, :n] = True
        index[i, :n] = e.mention_index
        kind[i, :n] = e.mention_kind
        support[i, :n] = e.mention_support
        rank[i, :n] = e.mention_rank
        target[i, :len(e.target)] = e.target
    out = {k: torch.from_numpy(v) for k, v in (
        ("task", task), ("task_mask", task_mask), ("mention_feats", feats),
        ("mention_mask", mention_mask), ("mention_index", index), ("mention_kind", kind),
        ("mention_support", support), ("mention_rank", rank), ("target", target))}
    if all(e.mention_texts is not None for e in examples):
        out.update(_text_table(examples, examples[0].task.shape[1], m_len))
    if all(e.target_states is not None and e.target for e in examples):
        out.update(_teacher_batch(examples, y_len, m_len))
    return out


def _text_table(examples: list[Example], dim: int, m_len: int) -> dict[str, torch.Tensor]:
    """The batch's distinct mention texts (U, dim), zeros first, and each mention's three rows
    in it (B, M, 3): a batch of ALFRED's holds ~1 % as many distinct texts as mention slots."""
    ids = np.concatenate([e.mention_texts for e in examples])
    distinct, first, inverse = np.unique(ids.reshape(-1), return_index=True,
                                         return_inverse=True)
    offsets = np.cumsum([0] + [len(e.mentions) for e in examples])
    # the text of flat slot k is mention k // 3's columns of slot k % 3
    example = np.searchsorted(offsets, first // 3, side="right") - 1
    # at least MIN_WORKING_ROWS rows (zeros past the texts) keep MKL's sgemm on its usual
    # path: a text's projection does not depend on how few texts its batch holds
    table = np.zeros((max(len(distinct) + 1, MIN_WORKING_ROWS), dim), np.float32)
    for row, (ex, k) in enumerate(zip(example.tolist(), first.tolist()), start=1):
        slot = k % 3
        table[row] = examples[ex].mention_feats[k // 3 - offsets[ex], slot * dim:(slot + 1) * dim]
    index = np.zeros((len(examples), m_len, 3), np.int64)
    rows = inverse.reshape(-1, 3) + 1
    for i, e in enumerate(examples):
        index[i, :len(e.mentions)] = rows[offsets[i]:offsets[i + 1]]
    return {"mention_texts": torch.from_numpy(table),
            "mention_text_index": torch.from_numpy(index)}


def _teacher_batch(examples: list[Example], y_len: int, m_len: int) -> dict[str, torch.Tensor]:
    """The examples' precomputed grammar states and pointer codes, padded as :meth:`logits`
    would compute them: after a plan's EOS neither changes (the last row repeats), and a padded
    mention's code is 0."""
    states = np.zeros((len(examples), y_len), np.int64)
    codes = np.zeros((len(examples), y_len, m_len), np.int64)
    for i, e in enumerate(examples):
        n, m = e.pointer_codes.shape
        states[i, :n] = e.target_states
        states[i, n:] = e.target_states[n - 1]
        codes[i, :n, :m] = e.pointer_codes
        codes[i, n:, :m] = e.pointer_codes[n - 1]
    return {"target_states": torch.from_numpy(states), "pointer_codes": torch.from_numpy(codes)}


# ----------------------------------------------------------------------------------- the model


def grammar_states(prev_tokens: torch.Tensor) -> torch.Tensor:
    """Grammar state before each position, from the tokens before it (BOS = start)."""
    b, n = prev_tokens.shape
    states = torch.empty(b, n, dtype=torch.long)
    state = torch.full((b,), NEED_VERB, dtype=torch.long)
    for t in range(n):
        states[:, t] = state
        state = _next_state(state, prev_tokens[:, t])
    return states


def _next_state(state: torch.Tensor, token: torch.Tensor) -> torch.Tensor:
    is_verb = (token > 0) & (token < N_VERB_TOKENS)
    is_arg = token >= N_VERB_TOKENS
    out = state.clone()
    out[is_verb] = NEED_ARG1
    out[is_arg & (state == NEED_ARG1)] = ARG2_OR_VERB
    out[is_arg & (state == ARG2_OR_VERB)] = AFTER_ARG2
    return out


def grammar_mask(state: torch.Tensor, mention_mask: torch.Tensor) -> torch.Tensor:
    """(B, N, V + M) allowed tokens for grammar states (B, N) and mention padding (B, M)."""
    b, n = state.shape
    m = mention_mask.shape[1]
    verbs_ok = (state != NEED_ARG1).unsqueeze(-1).expand(b, n, N_VERB_TOKENS)
    args_ok = ((state == NEED_ARG1) | (state == ARG2_OR_VERB)).unsqueeze(-1) \
        & mention_mask.unsqueeze(1)
    return torch.cat([verbs_ok, args_ok.expand(b, n, m)], dim=-1)


class TinyPlanner(nn.Module):
    def __init__(self, cfg: TinyConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.task_proj = nn.Linear(cfg.text_dim, d)
        self.mention_proj = nn.Linear(3 * cfg.text_dim + 2 + N_FLAGS + tricl_block(cfg), d)
        self._init_tricl_norm(cfg)
        # one message-passing step over G_k's support relation before the encoder: a thing
        # hears what it stands on / in, a place hears what it holds
        self.from_support = nn.Linear(d, d)
        self.from_contents = nn.Linear(d, d)
        self.rank_emb = nn.Embedding(9, d)  # task_ranks (0: not named by the task)
        # pointer state of each mention (pointer_state): times already named in the plan
        # (0..3+) x where the agent last went (that mention, or on / in it) x whether it holds
        # a named thing not yet moved; the last two come from G_k's relations only
        self.coverage_emb = nn.Embedding(16, d)
        self.index_emb = nn.Embedding(cfg.max_index + 1, d)
        self.kind_emb = nn.Embedding(3, d)
        self.segment_emb = nn.Embedding(2, d)
        enc_layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ffn_mult * d, cfg.dropout,
                                               batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(enc_layer, cfg.encoder_layers,
                                             enable_nested_tensor=False)
        self.token_emb = nn.Embedding(N_VERB_TOKENS + 1, d)  # EOS, verbs, BOS (last)
        self.arg_in = nn.Linear(d, d)
        self.pos_emb = nn.Embedding(cfg.max_target_tokens + 1, d)
        self.state_emb = nn.Embedding(4, d)
        dec_layer = nn.TransformerDecoderLayer(d, cfg.heads, cfg.ffn_mult * d, cfg.dropout,
                                               batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(dec_layer, cfg.decoder_layers)
        self.norm = nn.LayerNorm(d)
        self.verb_head = nn.Linear(d, N_VERB_TOKENS)
        self.pointer = nn.Linear(d, d)

    def _init_tricl_norm(self, cfg: TinyConfig) -> None:
        """The TriCL block's scaling (``tricl_norm``). Its PCA components spread 0.006-0.065
        beside text columns of about 0.04, and an untrained D is nearly constant: unscaled, one
        Linear over all columns barely sees the block."""
        if cfg.tricl_norm not in TRICL_NORMS:
            from gala_core.errors import ConfigError

            raise ConfigError(f"finetune.tiny.tricl_norm must be one of {', '.join(TRICL_NORMS)}, "
                              f"got {cfg.tricl_norm!r}", path="params.yaml")
        values = tricl_block(cfg) - 1  # the last column says whether a mention has a node
        if values <= 0 or cfg.tricl_norm == "none":
            return
        if cfg.tricl_norm == "layernorm":
            self.tricl_ln = nn.LayerNorm(values)
        else:  # statistics of the training mentions (fit_tricl_scale); saved with the weights
            self.register_buffer("tricl_mean", torch.zeros(values))
            self.register_buffer("tricl_scale", torch.ones(values))

    def fit_tricl_scale(self, examples: list[Example]) -> None:
        """``standardise``: each TriCL value column's mean and standard deviation over the
        training examples' mentions that have a TriCL node (a zero-variance column keeps scale
        1, as sklearn's StandardScaler); a no-op for the other settings."""
        if not hasattr(self, "tricl_mean"):
            return
        values = self.tricl_mean.numel()
        rows = np.concatenate([e.mention_feats[:, -(values + 1):] for e in examples])
        rows = rows[rows[:, -1] > 0, :-1].astype(np.float64)
        if not len(rows):
            return
        std = rows.std(axis=0)
        std[std == 0] = 1.0
        self.tricl_mean.copy_(torch.as_tensor(rows.mean(axis=0), dtype=torch.float32))
        self.tricl_scale.copy_(torch.as_tensor(std, dtype=torch.float32))

    def _mention_feats(self, feats: torch.Tensor) -> torch.Tensor:
        """The mention features with the TriCL block scaled (``tricl_norm``); mentions without
        a TriCL node (rooms, supports, padding) keep zeros there."""
        if self.cfg.tricl_norm == "none" or not tricl_block(self.cfg) > 1:
            return feats
        block = tricl_block(self.cfg)
        rest, vals, has = feats[..., :-block], feats[..., -block:-1], feats[..., -1:]
        if self.cfg.tricl_norm == "layernorm":
            vals = self.tricl_ln(vals)
        else:
            vals = (vals - self.tricl_mean) / self.tricl_scale
        return torch.cat([rest, vals * has, has], dim=-1)

    def encode(self, batch: dict[str, torch.Tensor]
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The encoder's memory (B, P, d), its padding mask (B, P) and the mentions' encodings
        (B, M, d); P is the longest example's task tokens + mentions (:func:`_pack`)."""
        task = self.task_proj(batch["task"]) + self.segment_emb.weight[0]
        ment = (self._project_mentions(batch)
                + self.index_emb(batch["mention_index"])
                + self.kind_emb(batch["mention_kind"]) + self.segment_emb.weight[1])
        ment = ment + self._relations(ment, batch.get("mention_support"))
        if "mention_rank" in batch:
            ment = ment + self.rank_emb(batch["mention_rank"])
        memory, pad, at = _pack(task, ment, batch["task_mask"], batch["mention_mask"])
        for layer in self.encoder.layers:
            memory = _encoder_layer(layer, memory, pad)
        return memory, pad, _gather_rows(memory, at)

    def _project_mentions(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """``mention_proj`` of the mention features (B, M, d). With the batch's text table
        (``collate``), the label / knowledge / area columns (3 x text_dim of the input) are
        projected once per distinct text and gathered, the same linear map summed in another
        order: an ALFRED batch repeats its few texts across ~70 times as many slots."""
        feats = self._mention_feats(batch["mention_feats"])
        if "mention_texts" not in batch:
            return self.mention_proj(feats)
        dim, weight = self.cfg.text_dim, self.mention_proj.weight
        out = nn.functional.linear(feats[..., 3 * dim:], weight[:, 3 * dim:],
                                   self.mention_proj.bias)
        # (U, 3, d): each distinct text projected by the label, knowledge and area columns;
        # row 3u + slot of its flat view is text u in that slot. An embedding lookup, not
        # indexing: its backward is a dense scatter, indexing's an accumulating index_put that
        # costs more than the projection saves
        per_text = torch.einsum("ut,dst->usd", batch["mention_texts"],
                                weight[:, :3 * dim].view(-1, 3, dim))
        rows = batch["mention_text_index"] * 3 + torch.arange(3)
        summed = nn.functional.embedding_bag(rows.view(-1, 3),
                                             per_text.reshape(-1, per_text.shape[-1]),
                                             mode="sum")
        return out + summed.view(out.shape)

    def _relations(self, ment: torch.Tensor, support: torch.Tensor | None) -> torch.Tensor:
        """Messages along the support relation (B, M, d): from each mention's support, and the
        mean over the mentions it supports. Zero where G_k gives no relation (``none``)."""
        if support is None:
            return torch.zeros_like(ment)
        b, m, d = ment.shape
        has = support >= 0
        idx = support.clamp(min=0)
        up = torch.gather(ment, 1, idx.unsqueeze(-1).expand(b, m, d)) * has.unsqueeze(-1)
        adj = nn.functional.one_hot(idx, m).float() * has.unsqueeze(-1)  # (B, child, parent)
        adj = adj.transpose(1, 2)  # (B, parent, child)
        down = adj @ ment / adj.sum(-1, keepdim=True).clamp(min=1)
        return self.from_support(up) + self.from_contents(down)

    def _embed(self, mentions: torch.Tensor, prev: torch.Tensor, states: torch.Tensor,
               positions: torch.Tensor) -> torch.Tensor:
        """Decoder inputs: previous token (verb / BOS embedding, or the pointed mention's
        encoding), its position and the grammar state the next token is chosen in."""
        b, n = prev.shape
        is_arg = prev >= N_VERB_TOKENS
        token_ids = torch.where(prev < 0, torch.full_like(prev, N_VERB_TOKENS),
                                torch.where(is_arg, torch.zeros_like(prev), prev))
        emb = self.token_emb(token_ids)
        arg_idx = (prev - N_VERB_TOKENS).clamp(min=0, max=mentions.shape[1] - 1)
        arg_vec = self.arg_in(torch.gather(mentions, 1, arg_idx.unsqueeze(-1).expand(
            b, n, mentions.shape[-1])))
        emb = torch.where(is_arg.unsqueeze(-1), arg_vec, emb)
        pos = positions.clamp(max=self.cfg.max_target_tokens)
        return emb + self.pos_emb(pos) + self.state_emb(states)

    def _head(self, h: torch.Tensor, mentions: torch.Tensor, states: torch.Tensor,
              mention_mask: torch.Tensor, coverage: torch.Tensor | None = None) -> torch.Tensor:
        """Masked logits; ``coverage`` (B, N, M): times each mention was pointed at before."""
        verb_logits = self.verb_head(h)
        q = self.pointer(h)
        ptr = torch.einsum("bnd,bmd->bnm", q, mentions)
        if coverage is not None:  # q . E[code]: the query decides which pointer state it wants
            per_code = torch.einsum("bnd,cd->bnc", q, self.coverage_emb.weight)
            ptr = ptr + torch.gather(per_code, 2, coverage)
        ptr = ptr / mentions.shape[-1] ** 0.5
        logits = torch.cat([verb_logits, ptr], dim=-1)
        return logits.masked_fill(~grammar_mask(states, mention_mask), float("-inf"))

    def logits(self, batch: dict[str, torch.Tensor], memory: torch.Tensor, pad: torch.Tensor,
               mentions: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        """Masked logits (B, N, V + M) for next tokens given previous tokens ``prev`` (B, N)."""
        n = prev.shape[1]
        teacher = "target_states" in batch and batch["target_states"].shape == prev.shape
        # state each next token is chosen in, and the pointer codes: precomputed for the
        # training targets (collate), else derived from prev
        states = (batch["target_states"] if teacher
                  else states_after(grammar_states(prev), prev))
        codes = (batch["pointer_codes"] if teacher
                 else pointer_state(prev, batch, mentions.shape[1]))
        x = self._embed(mentions, prev, states, torch.arange(n))
        for layer in self.decoder.layers:
            x = _decoder_layer(layer, x, memory, pad)
        return self._head(self.norm(x), mentions, states, batch["mention_mask"], codes)

    def _step(self, x: torch.Tensor, caches: list, memory_kv: list, pad: torch.Tensor
              ) -> torch.Tensor:
        """One incremental decoder position (B, 1, d): the pre-norm layers of
        ``nn.TransformerDecoderLayer`` with projected keys / values cached (self-attention:
        appended per position; cross-attention: the memory's, computed once)."""
        for i, layer in enumerate(self.decoder.layers):
            h = layer.norm1(x)
            q, k, v = _project(layer.self_attn, h, h)
            if caches[i] is not None:
                k = torch.cat([caches[i][0], k], dim=2)
                v = torch.cat([caches[i][1], v], dim=2)
            caches[i] = (k, v)
            x = x + layer.dropout1(_attend(layer.self_attn, q, k, v, None))
            h = layer.norm2(x)
            q = _project(layer.multihead_attn, h, None)[0]
            mk, mv = memory_kv[i]
            x = x + layer.dropout2(_attend(layer.multihead_attn, q, mk, mv, pad))
            h = layer.norm3(x)
            x = x + layer.dropout3(layer.linear2(layer.dropout(layer.activation(
                layer.linear1(h)))))
        return self.norm(x)

    def _memory_kv(self, memory: torch.Tensor) -> list:
        return [_project(layer.multihead_attn, None, memory)[1:] for layer in self.decoder.layers]

    def bos(self, b: int) -> torch.Tensor:
        return torch.full((b, 1), -1, dtype=torch.long)  # BOS: embedded as token N_VERB_TOKENS

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Mean token cross-entropy of the batch's targets (teacher forcing).

        The batch is encoded at once and decoded in groups of similar plan length
        (:func:`plan_length_groups`), each padded to its own longest plan: the same sum over
        the same tokens, less decoder padding (a length-bucketed batch of ALFRED's pads 42 % of
        its decoder positions, split in two 25 % fewer)."""
        memory, pad, mentions = self.encode(batch)
        target = batch["target"]
        valid = target != -100
        total = memory.new_zeros(())
        lengths = valid.sum(1)
        for rows in plan_length_groups(lengths):
            n = max(1, int(lengths[rows].max()))
            sub = {k: batch[k][rows][:, :n] if k in _PER_POSITION else batch[k][rows]
                   for k in _PER_ROW + _PER_POSITION if k in batch}
            width = max(1, int((~pad[rows]).sum(1).max()))  # its own longest memory
            sub_target = sub["target"]
            prev = torch.cat([self.bos(len(rows)), sub_target[:, :-1].clamp(min=0)], dim=1)
            # index_select, not indexing: its backward is an index_add, indexing's an
            # accumulating index_put ~3x slower
            logits = self.logits(sub, memory.index_select(0, rows)[:, :width],
                                 pad[rows, :width], mentions.index_select(0, rows), prev)
            logp = torch.log_softmax(logits.float(), dim=-1)
            picked = torch.gather(logp, 2, sub_target.clamp(min=0).unsqueeze(-1)).squeeze(-1)
            total = total + torch.where(sub_target != -100, picked,
                                        torch.zeros_like(picked)).sum()
        return -total / valid.sum().clamp(min=1)

    @torch.no_grad()
    def generate(self, batch: dict[str, torch.Tensor], max_new_tokens: int = 512,
                 temperature: float = 0.0, generator: torch.Generator | None = None,
                 copies: int = 1) -> tuple[list[list[int]], list[float], list[bool]]:
        """Greedy (temperature 0) or sampled decoding with a KV cache.

        ``copies`` = N decodes each of the batch's B records N times, as the batch of B x N
        rows ``records * N`` would (copy-major), from one encoding of the B records.

        A sequence that has ended leaves the working batch (its rows of the caches, memory and
        pointer state are dropped), so a batch no longer decodes every sequence for as long as
        its longest one: sampled candidates often end at 20 tokens beside one that runs to
        ``max_new_tokens``. Sampling still draws from the whole batch's (B, V) distribution,
        ended rows given a point mass, so the generator's stream, and every sample, is what it
        was with the ended rows decoded along.

        Returns (token lists, mean token log-probs, hit max_new_tokens without EOS).
        """
        memory, pad, mentions = self.encode(batch)
        kept = {k: batch[k] for k in ("mention_mask", "mention_support", "mention_rank")
                if k in batch}
        if copies > 1:
            memory, pad = memory.repeat(copies, 1, 1), pad.repeat(copies, 1)
            mentions = mentions.repeat(copies, 1, 1)
            kept = {k: v.repeat(copies, *([1] * (v.dim() - 1))) for k, v in kept.items()}
        b = memory.shape[0]
        n_m = mentions.shape[1]
        rows = torch.arange(b)  # the batch row of each working row
        work = _Working(
            prev=self.bos(b), state=torch.full((b, 1), NEED_VERB, dtype=torch.long),
            caches=[None] * len(self.decoder.layers), memory_kv=self._memory_kv(memory),
            pad=pad, mentions=mentions, batch=kept,
            counts=torch.zeros(b, n_m, dtype=torch.long),
            last=torch.full((b,), -1, dtype=torch.long), after_move=torch.zeros(b, dtype=torch.bool))
        done = torch.zeros(b, dtype=torch.bool)
        ended = torch.zeros(b, dtype=torch.bool)  # working rows that ended, not yet dropped
        out: list[torch.Tensor] = []
        total, count = torch.zeros(b), torch.zeros(b)
        for t in range(min(max_new_tokens, self.cfg.max_target_tokens)):
            x = self._embed(work.mentions, work.prev, work.state, torch.tensor([t]))
            h = self._step(x, work.caches, work.memory_kv, work.pad)
            cover = _pointer_code(work.counts, work.last, work.batch, n_m).unsqueeze(1)
            logits = self._head(h, work.mentions, work.state, work.batch["mention_mask"],
                                cover)[:, -1]
            logp = torch.log_softmax(logits, dim=-1)
            live = rows[~ended]
            if temperature > 0:
                probs = torch.zeros(b, logits.shape[1])
                probs[:, 0] = 1.0  # ended rows: a point mass, discarded below
                probs[live] = torch.softmax(logits / temperature, dim=-1)[~ended]
                nxt = torch.multinomial(probs, 1, generator=generator).squeeze(-1)[rows]
            else:
                nxt = logp.argmax(-1)
            nxt = torch.where(ended, torch.zeros_like(nxt), nxt)
            total[live] += logp.gather(1, nxt[:, None]).squeeze(-1)[~ended]
            count[live] += 1.0
            step = torch.zeros(b, dtype=torch.long)
            step[rows] = nxt
            out.append(step)
            work.prev = nxt[:, None]
            work.state = _next_state(work.state[:, 0], nxt)[:, None]
            work.counts, work.last, work.after_move = _advance(
                work.counts, work.last, work.after_move, nxt, n_m)
            ended |= nxt == EOS
            done[rows[ended]] = True
            if bool(done.all()):
                break
            # drop the ended rows once they are a quarter of the working batch (each drop
            # copies the caches: dropping at every EOS costs more than it saves)
            if len(rows) > MIN_WORKING_ROWS and 4 * int(ended.sum()) >= len(rows):
                keep = _rows_to_keep(ended)
                rows, ended = rows[keep], ended[keep]
                work.keep(keep)
        seqs = torch.stack(out, 1).tolist() if out else [[] for _ in range(b)]
        return seqs, (total / count.clamp(min=1)).tolist(), (~done).tolist()


# The working batch never shrinks below this many rows: MKL's sgemm sums a matrix of 1-3 rows
# along another path than a taller one (the last bit differs, measured on this project's
# AVX2 machines), and a row's logits must not depend on how many others are still decoding;
# 16 leaves a margin for CPUs whose small-matrix path is wider
MIN_WORKING_ROWS = 16


# the batch keys :meth:`TinyPlanner.logits` reads per row, and those with a plan position
_PER_ROW = ("mention_mask", "mention_support", "mention_rank", "mention_kind", "mention_index")
_PER_POSITION = ("target", "target_states", "pointer_codes")


def plan_length_groups(lengths: torch.Tensor, min_rows: int = 16) -> list[torch.Tensor]:
    """Rows of a batch in at most two groups by plan length (each sorted, shortest first):
    the split that pads the fewest decoder positions, if both groups keep ``min_rows`` rows.

    Args:
        lengths (Tensor): (B,) each row's plan tokens.
        min_rows (int, default 16): a smaller group pays more per row in per-op overhead
            than its padding costs.

    Returns:
        list[Tensor]: one or two (rows,) index tensors covering every row once.
    """
    order = torch.sort(lengths, stable=True).indices
    b = len(order)
    if b < 2 * min_rows:
        return [order]
    sorted_len = lengths[order]
    # padded positions if the first k rows form one group: k * len[k-1] + (b - k) * len[-1]
    k = torch.arange(min_rows, b - min_rows + 1)
    cost = k * sorted_len[k - 1] + (b - k) * sorted_len[-1]
    best = int(k[int(torch.argmin(cost))])
    if int(cost.min()) >= b * int(sorted_len[-1]):
        return [order]
    return [order[:best], order[best:]]


def _pack(task: torch.Tensor, ment: torch.Tensor, task_mask: torch.Tensor,
          mention_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each example's task tokens then its mentions, side by side, padding only at the end.

    Laid out as [all task slots | all mention slots], a batch pads to its longest task plus its
    most mentions, which on ALFRED's length-bucketed batches are different examples: 59 memory
    slots for 48 real ones on average. Packed, it pads to its longest task + mentions (50).
    The encoder has no positions (MiniLM's states carry the task's word order, embeddings the
    mentions' identity), so the layout changes no equation, only how much padding is computed.

    Args:
        task (Tensor): (B, T, d) task token encodings; ``task_mask`` (B, T) their real slots.
        ment (Tensor): (B, M, d) mention encodings; ``mention_mask`` (B, M) their real slots.
            Real slots come first in each row (``collate``).

    Returns:
        (Tensor, Tensor, Tensor): the packed memory (B, P, d), its padding mask (B, P), and
        (B, M) the memory slot of each mention (a padded mention points to slot 0).
    """
    b, t, d = task.shape
    m = ment.shape[1]
    n_task, n_ment = task_mask.sum(1, keepdim=True), mention_mask.sum(1, keepdim=True)
    width = max(1, int((n_task + n_ment).max()))
    slot = torch.arange(width).unsqueeze(0)  # (1, P)
    # source row of each packed slot in [task | mentions | one zero row]
    source = torch.where(slot < n_task, slot,
                         torch.where(slot < n_task + n_ment, t + slot - n_task, t + m))
    rows = torch.cat([task, ment, task.new_zeros(b, 1, d)], dim=1)
    memory = _gather_rows(rows, source)
    at = torch.where(mention_mask, n_task + torch.arange(m).unsqueeze(0), 0)
    return memory, slot >= n_task + n_ment, at


def _gather_rows(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """(B, K, d) rows ``index`` (B, K) of ``x`` (B, N, d)."""
    return torch.gather(x, 1, index.unsqueeze(-1).expand(*index.shape, x.shape[-1]))


def _rows_to_keep(ended: torch.Tensor) -> torch.Tensor:
    """(working rows,) bool: every row still decoding, and the first ended ones while fewer
    than ``MIN_WORKING_ROWS`` would be left."""
    keep = ~ended
    short = MIN_WORKING_ROWS - int(keep.sum())
    if short > 0:
        keep[torch.nonzero(ended).squeeze(-1)[:short]] = True
    return keep


@dataclass
class _Working:
    """The decoding state of the working rows (one sequence each): every sequence still
    decoding, and ended ones while dropping them would leave too few rows (``_rows_to_keep``)."""

    prev: torch.Tensor
    state: torch.Tensor
    caches: list
    memory_kv: list
    pad: torch.Tensor
    mentions: torch.Tensor
    batch: dict
    counts: torch.Tensor
    last: torch.Tensor
    after_move: torch.Tensor

    def keep(self, keep: torch.Tensor) -> None:
        """Drop the rows where ``keep`` (working rows,) is False."""
        for name in ("prev", "state", "pad", "mentions", "counts", "last", "after_move"):
            setattr(self, name, getattr(self, name)[keep])
        self.caches = [None if c is None else (c[0][keep], c[1][keep]) for c in self.caches]
        self.memory_kv = [(k[keep], v[keep]) for k, v in self.memory_kv]
        self.batch = {k: v[keep] for k, v in self.batch.items()}


def _project(mha: nn.MultiheadAttention, query: torch.Tensor | None,
             source: torch.Tensor | None) -> tuple:
    """(q, k, v) of ``nn.MultiheadAttention``'s packed input projection, heads split:
    (B, heads, N, d_head); q from ``query``, k and v from ``source`` (None: not computed)."""
    d = mha.embed_dim
    w, b = mha.in_proj_weight, mha.in_proj_bias

    def heads(t: torch.Tensor) -> torch.Tensor:
        return t.view(t.shape[0], t.shape[1], mha.num_heads, d // mha.num_heads).transpose(1, 2)

    q = heads(nn.functional.linear(query, w[:d], b[:d])) if query is not None else None
    if source is None:
        return q, None, None
    k = heads(nn.functional.linear(source, w[d:2 * d], b[d:2 * d]))
    v = heads(nn.functional.linear(source, w[2 * d:], b[2 * d:]))
    return q, k, v


def _encoder_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, pad: torch.Tensor
                   ) -> torch.Tensor:
    """``layer(x, src_key_padding_mask=pad)`` of a pre-norm (``norm_first``) layer, on its own
    weights: the same equations without ``nn.MultiheadAttention``'s (L, B, d) transposes and
    its q / k / v split copies, which cost ~4 % of a training step at these sizes.

    Args:
        layer (nn.TransformerEncoderLayer): the layer whose modules are used.
        x (Tensor): (B, P, d) inputs.
        pad (Tensor): (B, P) bool, True at padding (never attended to).

    Returns:
        Tensor: (B, P, d).
    """
    mha = layer.self_attn
    q, k, v = _packed_qkv(mha, layer.norm1(x))
    x = x + layer.dropout1(_attend(mha, q, k, v, pad, dropout=_dropout_of(mha)))
    return x + layer.dropout2(layer.linear2(layer.dropout(layer.activation(
        layer.linear1(layer.norm2(x))))))


def _decoder_layer(layer: nn.TransformerDecoderLayer, x: torch.Tensor, memory: torch.Tensor,
                   pad: torch.Tensor) -> torch.Tensor:
    """``layer(x, memory, tgt_mask=<causal>, memory_key_padding_mask=pad)`` of a pre-norm
    layer, as :func:`_encoder_layer`: causal self-attention, cross-attention to ``memory``
    (B, P, d) past its padding ``pad`` (B, P), the feed-forward block; ``x`` is (B, N, d)."""
    q, k, v = _packed_qkv(layer.self_attn, layer.norm1(x))
    x = x + layer.dropout1(_attend(layer.self_attn, q, k, v, None, causal=True,
                                   dropout=_dropout_of(layer.self_attn)))
    q, k, v = _project(layer.multihead_attn, layer.norm2(x), memory)
    x = x + layer.dropout2(_attend(layer.multihead_attn, q, k, v, pad,
                                   dropout=_dropout_of(layer.multihead_attn)))
    return x + layer.dropout3(layer.linear2(layer.dropout(layer.activation(
        layer.linear1(layer.norm3(x))))))


def _packed_qkv(mha: nn.MultiheadAttention, x: torch.Tensor) -> tuple:
    """Self-attention's (q, k, v), (B, heads, N, d_head) each, from one matrix multiply with
    the packed input projection."""
    b, n, d = x.shape
    qkv = nn.functional.linear(x, mha.in_proj_weight, mha.in_proj_bias)
    qkv = qkv.view(b, n, 3, mha.num_heads, d // mha.num_heads).permute(2, 0, 3, 1, 4)
    return qkv[0], qkv[1], qkv[2]


def _attend(mha: nn.MultiheadAttention, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor,
            key_padding_mask: torch.Tensor | None, causal: bool = False,
            dropout: float = 0.0) -> torch.Tensor:
    """Scaled dot-product attention over keys past ``key_padding_mask`` (B, S; True at
    padding), optionally causal, with attention dropout ``dropout``, then ``mha``'s output
    projection: (B, N, d)."""
    mask = None if key_padding_mask is None else ~key_padding_mask[:, None, None, :]
    out = nn.functional.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout,
                                                     is_causal=causal)
    b, _, n, _ = out.shape
    return mha.out_proj(out.transpose(1, 2).reshape(b, n, mha.embed_dim))


def _dropout_of(mha: nn.MultiheadAttention) -> float:
    """``mha``'s attention dropout as its own forward applies it: in training only."""
    return mha.dropout if mha.training else 0.0


MOVE_VERBS = tuple(1 + VERBS.index(v) for v in ("walk_to", "open") if v in VERBS)


def _advance(counts: torch.Tensor, last: torch.Tensor, after_move: torch.Tensor,
             token: torch.Tensor, n_mentions: int):
    """Pointer bookkeeping after one token (B,): per-mention counts, the last place the agent
    walked to or opened (-1: none yet) and whether the next argument is such a place."""
    is_arg = token >= N_VERB_TOKENS
    idx = (token - N_VERB_TOKENS).clamp(min=0, max=max(0, n_mentions - 1))
    counts = counts + nn.functional.one_hot(idx, max(1, n_mentions)) * is_arg.unsqueeze(-1)
    last = torch.where(is_arg & after_move, idx, last)
    is_verb = (token > 0) & (token < N_VERB_TOKENS)
    moving = torch.zeros_like(is_verb)
    for v in MOVE_VERBS:
        moving |= token == v
    after_move = torch.where(is_verb, moving, after_move & ~is_arg)
    return counts, last, after_move


def _pointer_code(counts: torch.Tensor, last: torch.Tensor, batch: dict, n_mentions: int
                  ) -> torch.Tensor:
    """(B, M) index into ``coverage_emb``: count (0..3) + 4 * at_last_place + 8 * holds_pending.

    ``at_last_place``: the mention is the place last walked to / opened, or stands on or in
    it; ``holds_pending``: something the task names and the plan has not named yet stands on
    or in it. Both read G_k's support relation (``mention_support``), so both are 0 without
    knowledge."""
    b = counts.shape[0]
    support = batch.get("mention_support")
    if support is None:
        support = torch.full((b, n_mentions), -1, dtype=torch.long)
    support = support[:, :n_mentions]
    rank = batch.get("mention_rank")
    rank = torch.zeros_like(support) if rank is None else rank[:, :n_mentions]
    arange = torch.arange(n_mentions).unsqueeze(0)
    has_last = (last >= 0).unsqueeze(-1)
    at = has_last & ((arange == last.unsqueeze(-1)) | (support == last.unsqueeze(-1)))
    pending_child = (rank > 0) & (counts == 0) & (support >= 0)
    return counts.clamp(max=3) + 4 * at.long() + 8 * _holds(support, pending_child,
                                                            n_mentions).long()


def _holds(support: torch.Tensor, pending: torch.Tensor, n_mentions: int) -> torch.Tensor:
    """(B, M) bool: mention j is the support of some mention i with ``pending[b, i]``.

    The rows' supports scattered into a (B, M) mask: the same booleans as summing a (B, M, M)
    one-hot of the supports over the pending mentions (what this did before: 9 of ALFRED's
    featurise seconds on a loaded machine), without building it."""
    holds = torch.zeros(support.shape[0], n_mentions, dtype=torch.bool, device=support.device)
    rows, cols = pending.nonzero(as_tuple=True)
    holds[rows, support[rows, cols]] = True
    return holds


def pointer_state(prev: torch.Tensor, batch: dict, n_mentions: int) -> torch.Tensor:
    """(B, N, M) :func:`_pointer_code` before the token chosen at each position, from the
    previous tokens ``prev`` (BOS first)."""
    b, n = prev.shape
    counts = torch.zeros(b, n_mentions, dtype=torch.long)
    last = torch.full((b,), -1, dtype=torch.long)
    after_move = torch.zeros(b, dtype=torch.bool)
    out = []
    for t in range(n):
        tok = prev[:, t]
        if t > 0 or bool((tok >= 0).any()):
            counts, last, after_move = _advance(counts, last, after_move,
                                                torch.where(tok < 0, torch.zeros_like(tok), tok)
                                                if t == 0 else tok, n_mentions)
        out.append(_pointer_code(counts, last, batch, n_mentions))
    return torch.stack(out, 1)


def states_after(states: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
    """The grammar state for the token *at* each position: the state after ``prev`` there."""
    return _next_state(states.reshape(-1), prev.reshape(-1)).reshape(states.shape)


# ------------------------------------------------------------------------------ save and load


def save_model(model: TinyPlanner, out_dir: str | Path, extra: dict) -> None:
    from safetensors.torch import save_file

    from gala_core.data.io import atomic_path, write_json

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(out_dir / "model.safetensors") as tmp:
        save_file(state, str(tmp), metadata={"format": "pt"})
    write_json({"backend": "tiny", "config": asdict(model.cfg), "verbs": list(VERBS), **extra},
               out_dir / "config.json")


def load_model(model_dir: str | Path) -> tuple[TinyPlanner, dict]:
    from safetensors.torch import load_file

    from gala_core.errors import GalaError

    model_dir = Path(model_dir)
    cfg_path = model_dir / "config.json"
    if not cfg_path.exists() or not (model_dir / "model.safetensors").exists():
        raise GalaError("no tiny planner here (config.json + model.safetensors); run "
                        "`dvc repro finetune` first", path=model_dir)
    meta = json.loads(cfg_path.read_text())
    if meta.get("verbs") != list(VERBS):
        raise GalaError("checkpoint was trained with another verb table; retrain it",
                        path=cfg_path)
    # settings a checkpoint from before they existed did not record: their old behaviour
    # (feed-forward 4 x d_model; the TriCL block fed unscaled)
    model = TinyPlanner(TinyConfig(**{"ffn_mult": 4, "tricl_norm": "none", **meta["config"]}))
    model.load_state_dict(load_file(str(model_dir / "model.safetensors")))
    model.eval()
    return model, meta
