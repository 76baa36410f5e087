"""The generative-model path of Step 1: a local transformers model answering prompts P.

The paper labels each hyperedge, z_i = M_LLM(L_i; P), and scores each attribute, r_j in [0, 1],
with a chat model (GPT / InternVL). This module is that path for users who have weights: it
loads a causal LM or an image-text-to-text model (InternVL3-hf, Qwen2.5-VL, ...) from a local
folder, never downloads, never runs remote code unless asked, and generates greedily in
batches. Each distinct prompt is generated once (a dataset repeats the same hyperedge and the
same "<label> that is <attribute>" many times), and an output the parser cannot read is
retried once with a stricter instruction appended, then recorded with its reason instead of
stopping the stage.

Parsers are plain functions on strings (``parse_score``, ``parse_choice``) so that they are
tested on canned good and bad outputs without a model.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from gala_core.errors import ConfigError

KINDS = ("auto", "causal", "image-text-to-text")


@dataclass(frozen=True)
class Parsed:
    """One answer: the parsed value (None when unreadable), the raw text and why it failed."""

    value: Any
    raw: str
    problem: str | None = None


# ------------------------------------------------------------------------------------ parsers

_NUMBER = re.compile(r"(?<![\w.])([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:e[-+]?\d+)?)\s*(%?)", re.I)


def parse_score(text: str) -> float | None:
    """The first number in ``text`` as a score in [0, 1]: ``"0.8"``, ``"Score: .25"``,
    ``"80%"`` (percent -> 0.8); other numbers are clipped to [0, 1]; ``None`` when there is
    no finite number."""
    if not isinstance(text, str):
        return None
    m = _NUMBER.search(text)
    if not m:
        return None
    try:
        value = float(m.group(1))
    except ValueError:
        return None
    if not math.isfinite(value):
        return None
    if m.group(2) == "%":
        value /= 100.0
    return min(1.0, max(0.0, value))


def _norm(text: str) -> str:
    return " ".join(re.findall(r"[a-z0-9]+", text.lower().replace("_", " ")))


def parse_choice(text: str, choices: Sequence[str], free_text: bool = False) -> str | None:
    """The choice ``text`` names first (word-bounded, case- and ``_``-insensitive; the longest
    choice wins at one position, so "dining room" beats "room"); with ``free_text`` an answer
    naming no choice is kept as its first line (cleaned, at most 5 words); else ``None``."""
    if not isinstance(text, str):
        return None
    body = " " + _norm(text) + " "
    best: tuple[int, int, str] | None = None
    for choice in choices:
        key = _norm(choice)
        if not key:
            continue
        pos = body.find(" " + key + " ")
        if pos >= 0 and (best is None or (pos, -len(key)) < (best[0], best[1])):
            best = (pos, -len(key), choice)
    if best is not None:
        return best[2]
    if free_text:
        first = next((ln for ln in text.splitlines() if _norm(ln)), "")
        words = _norm(first).split()
        words = words[1:] if words[:1] in (["a"], ["an"], ["the"]) else words
        return " ".join(words[:5]) or None
    return None


# ------------------------------------------------------------------------------------ model


@dataclass(frozen=True, kw_only=True)
class GenerationParams:
    model: str | None
    kind: str
    max_new_tokens: int
    batch_size: int
    device: str
    dtype: str
    chat_template: bool
    trust_remote_code: bool

    @classmethod
    def from_dict(cls, cfg: dict, where: str, stage_keys: tuple[str, ...] = ()) -> GenerationParams:
        """``stage_keys``: the keys of the section that the calling stage reads itself."""
        from gala_core.config import params_from

        p = params_from(cls, cfg, where, ignore=stage_keys)
        if p.kind not in KINDS:
            raise ConfigError(f"parameter '{where}.kind' must be one of {list(KINDS)}, got "
                              f"{p.kind!r}", path="params.yaml")
        for key in ("max_new_tokens", "batch_size"):
            if getattr(p, key) < 1:
                raise ConfigError(f"parameter '{where}.{key}' must be a positive integer, got "
                                  f"{getattr(p, key)!r}", path="params.yaml")
        return p


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:300]


class Generator:
    """Greedy, batched, cached generation with a local transformers model."""

    def __init__(self, params: GenerationParams, where: str):
        self.params, self.where = params, where
        path = params.model
        fix = (f"set {where}.model to a local transformers model folder, e.g. "
               f"`dvc exp run -S {where}=llm -S {where}.model=/path/to/model`")
        if not path:
            raise ConfigError(f"parameter '{where}.model' is empty: {fix}", path="params.yaml")
        if not os.path.isdir(path):
            raise ConfigError(f"model folder not found: {path} ({fix})", path="params.yaml")
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        try:
            import torch
            from transformers import AutoConfig

            config = AutoConfig.from_pretrained(path, trust_remote_code=params.trust_remote_code,
                                                local_files_only=True)
            self.kind = params.kind if params.kind != "auto" else self._detect_kind(config)
            dtype = (getattr(torch, params.dtype) if params.dtype != "auto" else "auto")
            if self.kind == "image-text-to-text":
                from transformers import AutoModelForImageTextToText, AutoProcessor

                self.processor = AutoProcessor.from_pretrained(
                    path, trust_remote_code=params.trust_remote_code, local_files_only=True)
                self.tokenizer = getattr(self.processor, "tokenizer", self.processor)
                self.model = AutoModelForImageTextToText.from_pretrained(
                    path, dtype=dtype, trust_remote_code=params.trust_remote_code,
                    local_files_only=True)
            else:
                from transformers import AutoModelForCausalLM, AutoTokenizer

                self.processor = None
                self.tokenizer = AutoTokenizer.from_pretrained(
                    path, trust_remote_code=params.trust_remote_code, local_files_only=True)
                self.model = AutoModelForCausalLM.from_pretrained(
                    path, dtype=dtype, trust_remote_code=params.trust_remote_code,
                    local_files_only=True)
            self.model.to(params.device).eval()
        except ConfigError:
            raise
        except Exception as exc:  # any library failure becomes one line naming the fix
            hint = ("it may need trust_remote_code (set "
                    f"{where}.trust_remote_code=true only for code you trust) or an -hf "
                    "conversion" if "trust_remote_code" in str(exc) else
                    "check that it holds config.json, the weights and a tokenizer")
            raise ConfigError(f"cannot load model {path} ({where}.model): {_first_line(exc)} "
                              f"({hint})",
                              path="params.yaml") from None
        self.tokenizer.padding_side = "left"  # decoder-only batching pads on the left
        if self.tokenizer.pad_token is None:
            self.tokenizer.pad_token = self.tokenizer.eos_token
        self._cache: dict[tuple[str, tuple[str, ...]], str] = {}
        self.n_generated = 0

    @staticmethod
    def _detect_kind(config: Any) -> str:
        from transformers.models.auto.modeling_auto import (
            MODEL_FOR_IMAGE_TEXT_TO_TEXT_MAPPING_NAMES,
        )

        return ("image-text-to-text" if config.model_type in MODEL_FOR_IMAGE_TEXT_TO_TEXT_MAPPING_NAMES
                else "causal")

    def _render(self, prompt: str) -> str:
        template = getattr(self.tokenizer, "chat_template", None)
        if self.params.chat_template and template:
            return self.tokenizer.apply_chat_template([{"role": "user", "content": prompt}],
                                                      tokenize=False, add_generation_prompt=True)
        return prompt

    def _generate_batch(self, prompts: list[str], images: list[tuple[str, ...]]) -> list[str]:
        import torch

        if self.kind == "image-text-to-text":
            from PIL import Image

            conversations = [[{"role": "user", "content": [
                *({"type": "image", "image": Image.open(p).convert("RGB")} for p in imgs),
                {"type": "text", "text": prompt}]}] for prompt, imgs in zip(prompts, images)]
            enc = self.processor.apply_chat_template(
                conversations, add_generation_prompt=True, tokenize=True, return_dict=True,
                return_tensors="pt", processor_kwargs={"padding": True})
            # pixel values must match the model's dtype (BatchFeature casts floats only)
            enc = enc.to(self.params.device, dtype=self.model.dtype) if any(images) else \
                enc.to(self.params.device)
        else:
            enc = self.tokenizer([self._render(p) for p in prompts], return_tensors="pt",
                                 padding=True, add_special_tokens=True)
            enc = enc.to(self.params.device)
        with torch.inference_mode():
            out = self.model.generate(**enc, max_new_tokens=self.params.max_new_tokens,
                                      do_sample=False, num_beams=1,
                                      pad_token_id=self.tokenizer.pad_token_id)
        new_tokens = out[:, enc["input_ids"].shape[1]:]
        return self.tokenizer.batch_decode(new_tokens, skip_special_tokens=True)

    def generate(self, prompts: Sequence[str], images: Sequence[Sequence[str]] | None = None,
                 progress: bool = False, desc: str = "generate") -> list[str]:
        """One output per prompt; each distinct (prompt, images) pair is generated once."""
        from tqdm import tqdm

        imgs = [tuple(i) for i in images] if images is not None else [()] * len(prompts)
        keys = list(zip(prompts, imgs))
        todo = sorted({k for k in keys if k not in self._cache})
        bs = self.params.batch_size
        for start in tqdm(range(0, len(todo), bs), desc=desc, unit="batch", disable=not progress):
            chunk = todo[start:start + bs]
            outs = self._generate_batch([p for p, _ in chunk], [i for _, i in chunk])
            self.n_generated += len(chunk)
            self._cache.update(zip(chunk, outs))
        return [self._cache[k] for k in keys]


def load_generator(cfg: dict, where: str, stage_keys: tuple[str, ...] = ()) -> Generator:
    """A :class:`Generator` from a params section (``area_label`` / ``counterfactual``) whose
    other keys, ``stage_keys``, the calling stage reads itself."""
    return Generator(GenerationParams.from_dict(cfg, where, stage_keys), where)


def generate_parsed(generator: Generator, prompts: Sequence[str],
                    parse: Callable[[str], Any], retry_suffix: str,
                    images: Sequence[Sequence[str]] | None = None, progress: bool = False,
                    desc: str = "generate") -> list[Parsed]:
    """Generate, parse, retry each unreadable answer once with ``retry_suffix`` appended to
    its prompt, and record the reason for what is still unreadable."""
    raw = generator.generate(prompts, images, progress=progress, desc=desc)
    values = [parse(r) for r in raw]
    bad = [i for i, v in enumerate(values) if v is None]
    if bad:
        retry_prompts = [prompts[i] + retry_suffix for i in bad]
        retry_images = [images[i] for i in bad] if images is not None else None
        retried = generator.generate(retry_prompts, retry_images, progress=progress,
                                     desc=desc + " (retry)")
        for i, text in zip(bad, retried):
            raw[i] = text
            values[i] = parse(text)
    return [Parsed(v, r, None if v is not None else
                   f"unparsable model output after one retry: {r.strip()[:80]!r} (raise "
                   "max_new_tokens or make the prompt ask for the answer format)")
            for v, r in zip(values, raw)]
