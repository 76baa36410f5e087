"""A pair classifier for Corr: a cross-encoder over (task text, reference plan, candidate plan).

ActPlan-1K's authors judged Corr with a BLEURT classifier over (reference, candidate); this is
the same idea on the offline all-MiniLM-L6-v2 (``gala_core.embeddings.default_model_dir``):
the encoder reads ``task [SEP] reference`` as the first segment and the candidate as the
second, truncated to ``max_tokens`` (longest segment first), mean-pools the token states and a
linear head gives the logit of "a person calls the candidate correct". Fine-tuned on train's
human labels (and synthetic negatives from train gold plans), with the lower ``freeze_layers``
encoder layers frozen to fit a CPU budget; seeded and run on ``num_threads`` torch threads, so
one machine gives one model.

Status: built and unit-tested on a tiny random config (``tests/test_pair.py``); it is not yet
trained on ActPlan-1K nor measured out of fold, and no judge reads it (``docs/judge.md``).
"""

from __future__ import annotations

import random
import time
from collections.abc import Sequence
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
    return PairModel(encoder, tokenizer, head, max_tokens)


def _batch(model: PairModel, rows: Sequence[dict]):
    pairs = [pair_texts(r.get("task"), r["reference"], r["candidate"]) for r in rows]
    return model.tokenizer([a for a, _ in pairs], [b for _, b in pairs], truncation=True,
                           max_length=model.max_tokens, padding=True, return_tensors="pt")


def _logits(model: PairModel, enc):
    out = model.encoder(**enc).last_hidden_state
    mask = enc["attention_mask"].unsqueeze(-1).to(out.dtype)
    pooled = (out * mask).sum(1) / mask.sum(1).clamp(min=1.0)
    return model.head(pooled).squeeze(-1)


def train_pair_model(model: PairModel, rows: Sequence[dict], *, epochs: int = 2,
                     lr: float = 3e-5, batch_size: int = 16, seed: int = 0,
                     num_threads: int = 1) -> dict:
    """Fine-tune ``model`` on ``rows`` (``task``, ``reference``, ``candidate`` step lists,
    ``label`` bool, optional ``weight``); returns the mean loss per epoch and the CPU seconds
    per step. The order of the rows is shuffled by a ``random.Random(seed)``."""
    import torch

    from gala_core.embeddings import torch_threads

    torch.manual_seed(seed)
    rng = random.Random(seed)
    opt = torch.optim.AdamW(model.parameters(), lr=lr)
    losses, steps, cpu = [], 0, 0.0
    model.encoder.train()
    with torch_threads(num_threads):
        for _ in range(epochs):
            order = list(range(len(rows)))
            rng.shuffle(order)
            total = 0.0
            for k in range(0, len(order), batch_size):
                c0 = time.process_time()
                chunk = [rows[i] for i in order[k:k + batch_size]]
                y = torch.tensor([float(r["label"]) for r in chunk])
                w = torch.tensor([float(r.get("weight", 1.0)) for r in chunk])
                loss = (torch.nn.functional.binary_cross_entropy_with_logits(
                    _logits(model, _batch(model, chunk)), y, reduction="none") * w).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(chunk)
                steps += 1
                cpu += time.process_time() - c0
            losses.append(total / max(1, len(rows)))
    model.encoder.eval()
    return {"epoch_loss": losses, "steps": steps, "cpu_s_per_step": cpu / max(1, steps)}


def predict_pair(model: PairModel, rows: Sequence[dict], *, batch_size: int = 32,
                 num_threads: int = 1) -> np.ndarray:
    """P(correct) of each row, in order."""
    import torch

    from gala_core.embeddings import torch_threads

    out = []
    model.encoder.eval()
    with torch.no_grad(), torch_threads(num_threads):
        for k in range(0, len(rows), batch_size):
            out.append(torch.sigmoid(_logits(model, _batch(model, rows[k:k + batch_size])))
                       .double().numpy())
    return np.concatenate(out) if out else np.zeros(0)
