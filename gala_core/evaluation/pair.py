"""A pair classifier for Corr: a cross-encoder over (task text, reference plan, candidate plan).

ActPlan-1K's authors judged Corr with a BLEURT classifier over (reference, candidate); this is
the same idea on the offline all-MiniLM-L6-v2 (``gala_core.embeddings.default_model_dir``):
the encoder reads ``task [SEP] reference`` as the first segment and the candidate as the
second, truncated to ``max_tokens`` (longest segment first), mean-pools the token states and a
linear head gives the logit of "a person calls the candidate correct". Fine-tuned on train's
human labels (and synthetic negatives from train gold plans), with the lower ``freeze_layers``
encoder layers frozen to fit a CPU budget; seeded and run on ``num_threads`` torch threads, so
one machine gives one model.

With lower layers frozen, training runs the frozen part once per row (:func:`frozen_states`,
in eval mode: no dropout there) and only the upper layers per step. :func:`oof_pair_probs`
trains one model per activity fold and predicts the held-out fold (``measure/judge_pair.py``,
``results/judge_pair.json``); no committed judge reads it (``docs/judge.md``).
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

#: How plan steps are joined into one segment.
STEP_SEP = "; "


def pair_texts(task: str | None, reference: Sequence[str], candidate: Sequence[str]
               ) -> tuple[str, str]:
    """(first segment, second segment): ``task [SEP] reference`` and the candidate."""
    return f"{task or ''} [SEP] {STEP_SEP.join(reference)}", STEP_SEP.join(candidate)


@dataclass
class PairModel:
    """The encoder, its tokenizer and the head (``torch.nn.Linear(hidden, 1)``)."""

    encoder: object
    tokenizer: object
    head: object
    max_tokens: int
    frozen: int = 0  # encoder layers frozen (the embeddings too when > 0)

    def parameters(self):
        return [p for m in (self.encoder, self.head) for p in m.parameters() if p.requires_grad]


def load_pair_model(model_dir: str | None = None, *, config=None, tokenizer_dir: str | None = None,
                    max_tokens: int = 256, freeze_layers: int = 0, seed: int = 0) -> PairModel:
    """MiniLM from ``model_dir`` (default: the offline package), or a random encoder of
    ``config`` (a ``transformers`` config, for tests) with the MiniLM tokenizer; the embeddings
    and the lower ``freeze_layers`` layers frozen; the head initialised from ``seed``."""
    import torch
    from transformers import AutoModel, AutoTokenizer

    from gala_core.embeddings import default_model_dir

    torch.manual_seed(seed)
    base = model_dir or default_model_dir()
    tokenizer = AutoTokenizer.from_pretrained(tokenizer_dir or base, local_files_only=True)
    encoder = (AutoModel.from_config(config) if config is not None
               else AutoModel.from_pretrained(base, local_files_only=True))
    if freeze_layers > 0:
        for p in encoder.embeddings.parameters():
            p.requires_grad_(False)
        for layer in encoder.encoder.layer[:freeze_layers]:
            for p in layer.parameters():
                p.requires_grad_(False)
    head = torch.nn.Linear(encoder.config.hidden_size, 1)
    return PairModel(encoder, tokenizer, head, max_tokens, max(0, freeze_layers))


def _batch(model: PairModel, rows: Sequence[dict]):
    pairs = [pair_texts(r.get("task"), r["reference"], r["candidate"]) for r in rows]
    return model.tokenizer([a for a, _ in pairs], [b for _, b in pairs], truncation=True,
                           max_length=model.max_tokens, padding=True, return_tensors="pt")


def _logits(model: PairModel, enc):
    return _pooled_logits(model, model.encoder(**enc).last_hidden_state, enc["attention_mask"])


def _layers(model: PairModel):
    return model.encoder.encoder.layer


def _run_layers(layers, hidden, mask):
    """``hidden`` through ``layers`` with the padding masked out (an additive mask, as
    BERT's eager and SDPA attention both read it)."""
    import torch

    ext = (1.0 - mask[:, None, None, :].to(hidden.dtype)) * torch.finfo(hidden.dtype).min
    for layer in layers:
        out = layer(hidden, ext)
        hidden = out[0] if isinstance(out, tuple) else out
    return hidden


def frozen_states(model: PairModel, rows: Sequence[dict], *, batch_size: int = 32) -> list:
    """Each row's token states after the embeddings and the ``model.frozen`` lower layers
    (eval mode, no gradient), padding stripped: what every training step would recompute."""
    import torch

    out = []
    model.encoder.eval()
    with torch.no_grad():
        for k in range(0, len(rows), batch_size):
            enc = _batch(model, rows[k:k + batch_size])
            hidden = model.encoder.embeddings(input_ids=enc["input_ids"],
                                              token_type_ids=enc.get("token_type_ids"))
            hidden = _run_layers(_layers(model)[:model.frozen], hidden, enc["attention_mask"])
            for i, n in enumerate(enc["attention_mask"].sum(1).tolist()):
                out.append(hidden[i, :n].clone())
    return out


def _padded(states: Sequence):
    """(states [batch, longest, hidden] zero-padded, attention mask) of a list of states."""
    import torch

    longest = max(len(h) for h in states)
    hidden = torch.zeros(len(states), longest, states[0].shape[-1], dtype=states[0].dtype)
    mask = torch.zeros(len(states), longest, dtype=torch.long)
    for i, h in enumerate(states):
        hidden[i, :len(h)] = h
        mask[i, :len(h)] = 1
    return hidden, mask


def _pooled_logits(model: PairModel, hidden, mask):
    m = mask.unsqueeze(-1).to(hidden.dtype)
    pooled = (hidden * m).sum(1) / m.sum(1).clamp(min=1.0)
    return model.head(pooled).squeeze(-1)


def top_logits(model: PairModel, states: Sequence):
    """Logits of rows from their :func:`frozen_states`, through the trainable upper layers."""
    hidden, mask = _padded(states)
    return _pooled_logits(model, _run_layers(_layers(model)[model.frozen:], hidden, mask), mask)


def train_pair_model(model: PairModel, rows: Sequence[dict], *, epochs: int = 2,
                     lr: float = 3e-5, head_lr: float | None = None, batch_size: int = 16,
                     seed: int = 0, num_threads: int = 1, states: Sequence | None = None
                     ) -> dict:
    """Fine-tune ``model`` on ``rows`` (``task``, ``reference``, ``candidate`` step lists,
    ``label`` bool, optional ``weight``).

    Args:
        lr (float): the encoder's learning rate.
        head_lr (float | None): the freshly initialised head's (default ``lr``).
        seed (int): shuffles the rows (``random.Random(seed)``) and seeds torch.
        states (Sequence | None): the rows' :func:`frozen_states`, when already computed.

    Returns:
        dict: the mean loss per epoch, the steps, the CPU seconds per step and the CPU seconds
        of the frozen layers' one pass (:func:`frozen_states`, when ``model.frozen`` > 0).
    """
    import torch

    from gala_core.embeddings import torch_threads

    torch.manual_seed(seed)
    rng = random.Random(seed)
    opt = torch.optim.AdamW([
        {"params": [p for p in model.encoder.parameters() if p.requires_grad], "lr": lr},
        {"params": list(model.head.parameters()), "lr": head_lr or lr}])
    losses, steps, cpu, frozen_cpu = [], 0, 0.0, 0.0
    with torch_threads(num_threads):
        if model.frozen > 0 and states is None:
            c0 = time.process_time()
            states = frozen_states(model, rows)
            frozen_cpu = time.process_time() - c0
        model.encoder.train()
        for _ in range(epochs):
            order = list(range(len(rows)))
            rng.shuffle(order)
            total = 0.0
            for k in range(0, len(order), batch_size):
                c0 = time.process_time()
                idx = order[k:k + batch_size]
                chunk = [rows[i] for i in idx]
                y = torch.tensor([float(r["label"]) for r in chunk])
                w = torch.tensor([float(r.get("weight", 1.0)) for r in chunk])
                logits = (top_logits(model, [states[i] for i in idx]) if states is not None
                          else _logits(model, _batch(model, chunk)))
                loss = (torch.nn.functional.binary_cross_entropy_with_logits(
                    logits, y, reduction="none") * w).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(chunk)
                steps += 1
                cpu += time.process_time() - c0
            losses.append(total / max(1, len(rows)))
    model.encoder.eval()
    return {"epoch_loss": losses, "steps": steps, "cpu_s_per_step": cpu / max(1, steps),
            "frozen_cpu_s": frozen_cpu}


def predict_pair(model: PairModel, rows: Sequence[dict], *, batch_size: int = 32,
                 num_threads: int = 1, states: Sequence | None = None) -> np.ndarray:
    """P(correct) of each row, in order (from the rows' :func:`frozen_states` when given)."""
    import torch

    from gala_core.embeddings import torch_threads

    out = []
    model.encoder.eval()
    with torch.no_grad(), torch_threads(num_threads):
        for k in range(0, len(rows), batch_size):
            logits = (top_logits(model, states[k:k + batch_size]) if states is not None
                      else _logits(model, _batch(model, rows[k:k + batch_size])))
            out.append(torch.sigmoid(logits).double().numpy())
    return np.concatenate(out) if out else np.zeros(0)


def _pick(states: Sequence | None, idx: Sequence[int]) -> list | None:
    return [states[i] for i in idx] if states is not None else None


def oof_pair_probs(load: Callable[[], PairModel], rows: Sequence[dict],
                   groups: Sequence[str], train: Sequence[bool], folds: Sequence[set[str]], *,
                   on_fold: Callable[[int, dict], None] | None = None, **train_kw
                   ) -> tuple[np.ndarray, list[dict]]:
    """Out-of-fold P(correct) of every row: per fold, a fresh model (``load()``) trained on the
    ``train`` rows whose group is not held out, predicting every row whose group is.

    With frozen lower layers (``load().frozen`` > 0) their states are computed once for all
    rows and shared by the folds: every ``load()`` must give the same frozen weights (a
    pretrained encoder, or one seed).

    Args:
        load: a fresh, seeded model per call (a ``functools.partial`` of
            :func:`load_pair_model`).
        rows / groups: the pairs and each one's group (the activity).
        train: whether each row is a training pair (the others are only predicted).
        folds: the held-out groups of each fold (``judge_fit._folds``).
        on_fold: called with (fold index, its log) after each fold (progress).
        train_kw: :func:`train_pair_model`'s keywords.

    Returns:
        (the probabilities, NaN where a row's group is in no fold; one log per fold: its
        training and predicted rows, the training log, the prediction CPU seconds; the frozen
        pass's CPU seconds in the first).
    """
    from gala_core.embeddings import torch_threads

    probs = np.full(len(rows), np.nan)
    logs, states, frozen_cpu = [], None, 0.0
    for k, held in enumerate(folds):
        model = load()
        if model.frozen > 0 and states is None:
            c0 = time.process_time()
            with torch_threads(train_kw.get("num_threads", 1)):
                states = frozen_states(model, rows)
            frozen_cpu = time.process_time() - c0
        tr = [i for i, (g, t) in enumerate(zip(groups, train)) if t and g not in held]
        idx = [i for i, g in enumerate(groups) if g in held]
        log = train_pair_model(model, [rows[i] for i in tr], states=_pick(states, tr),
                               **train_kw)
        c0 = time.process_time()
        probs[idx] = predict_pair(model, [rows[i] for i in idx], states=_pick(states, idx),
                                  num_threads=train_kw.get("num_threads", 1))
        log = {"fold": k, "n_train": len(tr), "n_predicted": len(idx), **log,
               "predict_cpu_s": time.process_time() - c0,
               "frozen_cpu_s": frozen_cpu if k == 0 else 0.0}
        logs.append(log)
        if on_fold is not None:
            on_fold(k, log)
    return probs, logs


def negative_plans(samples: Sequence[dict], *, seed: int, kinds: Sequence[str]
                   ) -> dict[tuple[str, str, str], list[str]]:
    """The synthetic negatives' plans by (gold-pair source, sample id, kind), made as
    ``pipeline.fit_judge.negative_rows`` makes them (one call per cross-gold source)."""
    from gala_core.evaluation.metrics import CROSS_GOLD
    from gala_core.evaluation.negatives import make_negatives

    return {(source, n["sample_id"], n["kind"]): list(n["plan"])
            for source, (plan_col, _) in CROSS_GOLD.items()
            for n in make_negatives(samples, plan_col, seed=seed, kinds=kinds)}


def pair_inputs(samples: Sequence[dict], rows: dict, neg_plans: dict | None = None
                ) -> dict[str, list[dict]]:
    """The pair classifier's inputs of the judge's scored rows, in their order.

    Args:
        samples: SAMPLES rows (``sample_id``, ``task``, the plan columns).
        rows: ``labelled`` (a shipped plan against its source's reference,
            ``data.sources.SHIPPED_SOURCES``, with ``label``), ``gold`` (one gold style against
            the other, ``metrics.CROSS_GOLD``) and optionally ``negatives`` (a negative of a
            gold pair against that pair's reference) row lists.
        neg_plans: :func:`negative_plans`, needed when ``rows`` has negatives.

    Returns:
        dict: per key of ``rows``, one ``task`` / ``reference`` / ``candidate`` / ``activity``
        dict per row (``label`` on the labelled rows, False on the negatives, True on gold).
    """
    from gala_core.data.sources import SHIPPED_SOURCES
    from gala_core.evaluation.metrics import CROSS_GOLD

    by_id = {s["sample_id"]: s for s in samples}

    def make(r: dict, plan: Sequence[str] | None, ref_col: str, label: bool) -> dict:
        s = by_id.get(r["sample_id"])
        if s is None:
            raise KeyError(f"scored row {r['source']}/{r['sample_id']} has no sample")
        return {"task": s.get("task"), "reference": list(s.get(ref_col) or []),
                "candidate": list(plan or []), "label": bool(label), "activity": r["activity"]}

    out = {"labelled": [], "gold": []}
    for r in rows["labelled"]:
        plan_col, ref_col = SHIPPED_SOURCES[r["source"]]
        out["labelled"].append(make(r, by_id.get(r["sample_id"], {}).get(plan_col), ref_col,
                                    r["label"]))
    for r in rows["gold"]:
        plan_col, ref_col = CROSS_GOLD[r["source"]]
        out["gold"].append(make(r, by_id.get(r["sample_id"], {}).get(plan_col), ref_col, True))
    if rows.get("negatives"):
        if neg_plans is None:
            raise ValueError("pair_inputs: negatives given without their plans (neg_plans)")
        out["negatives"] = []
        for r in rows["negatives"]:
            key = (r["source"], r["sample_id"], r["kind"])
            if key not in neg_plans:
                raise KeyError(f"negative {key} was not remade (seed or kinds differ from the "
                               "scored rows')")
            out["negatives"].append(make(r, neg_plans[key], CROSS_GOLD[r["source"]][1], False))
    return out


def subsample(n_rows: int, n: int, seed: int) -> list[int]:
    """``n`` of ``range(n_rows)`` drawn by ``random.Random(seed)``, sorted (all if fewer)."""
    if n >= n_rows:
        return list(range(n_rows))
    return sorted(random.Random(seed).sample(range(n_rows), n))
