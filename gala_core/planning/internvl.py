"""The ``internvl`` backend: InternVL3 through Hugging Face transformers, for GPU nodes.

The model is loaded with ``AutoModelForImageTextToText`` from a local folder
(``finetune.internvl.model_path``, e.g. OpenGVLab/InternVL3-8B-hf; nothing is downloaded, no
remote code). Each SFT record becomes one ChatML conversation (InternVL3's language model is
Qwen2.5): the human turn with every ``<image>`` expanded to ``<img>`` + ``image_seq_length`` x
``<IMG_CONTEXT>`` + ``</img>``, the gpt turn as the assistant's answer. Loss is on the answer
tokens only (prompt tokens are labelled -100). Frames are resized to ``image_size`` (448 x 448,
one tile per frame, ImageNet normalisation as InternVL); a frame that fails to load is dropped
from its record with the reason counted in the stage summary, the record stays (text-only is a
valid sample). A training micro-batch without any image still runs the vision tower, on one
dummy image whose block sits in the padding (attention mask 0, labels -100, after every real
token): its gradient is exactly zero, but every rank runs the same modules, so ZeRO-3's
parameter gathers stay in step and DDP sees no unused parameter (InternVL's own trainer feeds a
dummy image for text-only items for the same reason).

A record longer than ``max_length`` tokens is cut inside the user turn only, in this order: the
tail of the knowledge text (G_k), then the tail of the task text, then any other user text;
the system turn, the chat headers, every ``<img>`` / ``<IMG_CONTEXT>`` / ``</img>`` token and the
answer are kept. Only when images, chat structure and answer alone exceed ``max_length`` is the
answer's tail cut. Both are counted in the stage summary.

Training (``gala_core.planning.train``) is full fine-tuning or LoRA (``peft``) on the language
model (the ViT frozen by default, as InternVL's reference fine-tune), gradient checkpointing,
under ``accelerate launch`` with a config from ``conf/accelerate/`` (DeepSpeed ZeRO-1 for the 8B
model by default). Weights are loaded in bf16 only where something keeps an fp32 master copy
(DeepSpeed's bf16 optimiser) or nothing is updated in bf16 (LoRA over a frozen base, whose
adapters peft keeps in fp32); otherwise in fp32, with bf16 autocast for the compute
(:func:`weights_dtype`), since AdamW updates of size lr 2e-5 mostly round away on bf16 weights.
The paper's recipe (30 epochs, Adam, lr 2e-5, no weight decay, global batch 128, at most 512
new tokens) is ``conf/finetune/internvl.yaml``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from gala_core.errors import GalaError
from gala_core.planning.records import IMAGE_TOKEN

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
SYSTEM_PROMPT = ("You are a household robot planner. Answer with the plan only, one "
                 "action(object) step per line.")


@dataclass(kw_only=True)
class InternVLOptions:
    model_path: str
    method: str  # full | lora
    lora_lr: float  # LoRA's learning rate (finetune.lr is full fine-tuning's)
    lora_r: int
    lora_alpha: int
    lora_dropout: float
    lora_target_modules: list[str]
    freeze_vision: bool
    gradient_checkpointing: bool
    image_size: int
    max_length: int
    attn_implementation: str

    @classmethod
    def from_params(cls, cfg: dict) -> "InternVLOptions":
        from gala_core.config import params_from

        opts = params_from(cls, cfg, "finetune.internvl")
        if opts.method not in ("full", "lora"):
            from gala_core.errors import ConfigError

            raise ConfigError(f"finetune.internvl.method must be full or lora, got "
                              f"{opts.method!r}", path="params.yaml")
        return opts


def check_model_path(path: str | Path) -> Path:
    p = Path(path)
    if not p.is_dir() or not (p / "config.json").exists():
        raise GalaError("InternVL model folder not found (needs config.json and weights); "
                        "download it once, e.g. `huggingface-cli download "
                        "OpenGVLab/InternVL3-8B-hf --local-dir models/InternVL3-8B-hf`, and set "
                        "finetune.internvl.model_path", path=p)
    return p


def weights_dtype(method: str, mixed_precision: str, deepspeed: bool) -> torch.dtype:
    """The dtype to load trainable weights in, so that no optimiser update is lost to rounding.

    Args:
        method (str): ``full`` or ``lora``.
        mixed_precision (str): ``no``, ``bf16`` or ``fp16`` (``finetune.mixed_precision``).
        deepspeed (bool): whether DeepSpeed runs the optimiser (its bf16 mode keeps fp32 master
            weights and Adam states, so bf16 weights are safe there).

    Returns:
        torch.dtype: bf16 under DeepSpeed with bf16, or for LoRA with bf16 (the frozen base in
        bf16, the adapters in fp32); fp32 otherwise (full fine-tuning under DDP / one process:
        fp32 master weights, bf16 autocast for the compute).
    """
    if mixed_precision == "bf16" and (deepspeed or method == "lora"):
        return torch.bfloat16
    return torch.float32


def load_model(path: str | Path, dtype: torch.dtype = torch.bfloat16,
               attn_implementation: str = "sdpa"):
    from transformers import AutoModelForImageTextToText, AutoTokenizer

    p = check_model_path(path)
    model = AutoModelForImageTextToText.from_pretrained(
        str(p), dtype=dtype, attn_implementation=attn_implementation, local_files_only=True,
        trust_remote_code=False)
    tokenizer = AutoTokenizer.from_pretrained(str(p), local_files_only=True,
                                              trust_remote_code=False)
    return model, tokenizer


class InternVLPlanner:
    """Turns SFT records into model inputs, and back: loss and generation for one model."""

    def __init__(self, model, tokenizer, opts: InternVLOptions, image_root: str | Path = "."):
        self.model = model
        self.tokenizer = tokenizer
        self.opts = opts
        self.image_root = Path(image_root)
        cfg = model.config
        self.image_seq_length = int(getattr(cfg, "image_seq_length", 256))
        self.start_image, self.end_image = "<img>", "</img>"
        self.image_token_id = int(cfg.image_token_id)
        self.feed_dummy_image = True  # training collate: see the module docstring
        self.im_end_id = tokenizer.convert_tokens_to_ids("<|im_end|>")
        if self.im_end_id is None or self.im_end_id == tokenizer.unk_token_id:
            self.im_end_id = tokenizer.eos_token_id
        self.pad_id = tokenizer.pad_token_id if tokenizer.pad_token_id is not None \
            else self.im_end_id
        self.vision_dtype = next(model.parameters()).dtype

    # -- inputs --------------------------------------------------------------------------------

    def load_frames(self, frames: list[str]) -> tuple[torch.Tensor | None, list[bool], list[str]]:
        """(pixel_values (n, 3, S, S), loaded flags, problems) for the record's frames."""
        from PIL import Image

        size = self.opts.image_size
        mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
        std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
        pixels, ok, problems = [], [], []
        for rel in frames:
            path = self.image_root / rel
            try:
                with Image.open(path) as img:
                    img = img.convert("RGB").resize((size, size), Image.BICUBIC)
                    data = torch.frombuffer(bytearray(img.tobytes()), dtype=torch.uint8)
                t = data.view(size, size, 3).permute(2, 0, 1).float() / 255.0
                pixels.append((t - mean) / std)
                ok.append(True)
            except Exception as exc:  # noqa: BLE001 - PIL raises many types for bad files
                ok.append(False)
                problems.append(f"frame failed to load: {path}: {type(exc).__name__}: {exc}")
        if not pixels:
            return None, ok, problems
        return torch.stack(pixels).to(self.vision_dtype), ok, problems

    def _ids(self, text: str) -> list[int]:
        return self.tokenizer(text, add_special_tokens=False)["input_ids"] if text else []

    def image_block(self) -> list[int]:
        """``<img>`` + ``image_seq_length`` x ``<IMG_CONTEXT>`` + ``</img>`` as token ids."""
        return (self._ids(self.start_image) + [self.image_token_id] * self.image_seq_length
                + self._ids(self.end_image))

    def _prompt_segments(self, record: dict, loaded: list[bool]) -> list[tuple[list[int], int]]:
        """The prompt as (token ids, cut priority) segments; priority 0 is never cut.

        Cut first: knowledge text (3), then task text (2), then other user text (1). Segments are
        tokenized apart, so a cut never splits a special token.
        """
        head = f"<|im_start|>system\n{SYSTEM_PROMPT}<|im_end|>\n<|im_start|>user\n"
        segments: list[tuple[list[int], int]] = [(self._ids(head), 0)]
        spans = [((record.get("knowledge_xml") or "").strip(), 3),
                 ((record.get("task") or "").strip(), 2)]
        parts = (record["prompt"] or "").split(IMAGE_TOKEN)
        for i, part in enumerate(parts):
            if i > 0 and i - 1 < len(loaded) and loaded[i - 1]:
                segments.append((self.image_block(), 0))
            for text, priority in _split_spans(part, spans):
                segments.append((self._ids(text), priority))
        segments.append((self._ids("<|im_end|>\n<|im_start|>assistant\n"), 0))
        return segments

    def encode(self, record: dict, with_target: bool = True) -> dict[str, Any]:
        """input_ids / labels / pixel_values of one record, with per-record problems."""
        pixel_values, loaded, problems = self.load_frames(list(record["frames"] or []))
        segments = self._prompt_segments(record, loaded)
        answer = []
        if with_target:
            answer = self._ids(record["target"]) + [self.im_end_id]
        over = sum(len(s) for s, _ in segments) + len(answer) - self.opts.max_length
        truncated = over > 0
        if over > 0:  # cut user text only, tail first, knowledge before task before the rest
            for priority in (3, 2, 1):
                for k in reversed(range(len(segments))):
                    ids, prio = segments[k]
                    if prio != priority or over <= 0:
                        continue
                    cut = min(over, len(ids))
                    segments[k] = (ids[:len(ids) - cut], prio)
                    over -= cut
            problems.append(f"over max_length={self.opts.max_length}: user text truncated")
        if over > 0 and answer:  # images + chat structure + answer alone do not fit
            answer = answer[:max(1, len(answer) - over)]
            problems.append(f"over max_length={self.opts.max_length} without any user text: "
                            "answer truncated")
        ids = [t for s, _ in segments for t in s]
        return {"input_ids": ids, "labels": [-100] * len(ids) + answer if with_target else None,
                "answer": answer, "pixel_values": pixel_values, "problems": problems,
                "truncated": truncated, "sample_id": record["sample_id"]}

    def collate(self, items: list[dict], left_pad: bool = False) -> dict[str, Any]:
        seqs = [it["input_ids"] + (it["answer"] if it["labels"] is not None else [])
                for it in items]
        width = max(len(s) for s in seqs)
        pixels = [it["pixel_values"] for it in items if it["pixel_values"] is not None]
        dummy_row = None
        training = not left_pad and any(it["labels"] is not None for it in items)
        if training and not pixels and self.feed_dummy_image:
            # no image in this micro-batch: a dummy image block in the padding of the shortest
            # row, after its last real token (causal attention: no real token reads it)
            block = self.image_block()
            dummy_row = min(range(len(seqs)), key=lambda i: (len(seqs[i]), i))
            width = max(width, len(seqs[dummy_row]) + len(block))
        ids = torch.full((len(items), width), self.pad_id, dtype=torch.long)
        mask = torch.zeros((len(items), width), dtype=torch.long)
        labels = torch.full((len(items), width), -100, dtype=torch.long)
        for i, (it, s) in enumerate(zip(items, seqs)):
            sl = slice(width - len(s), width) if left_pad else slice(0, len(s))
            ids[i, sl] = torch.tensor(s)
            mask[i, sl] = 1
            if it["labels"] is not None:
                labels[i, sl] = torch.tensor(it["labels"])
        if dummy_row is not None:
            start = len(seqs[dummy_row])
            ids[dummy_row, start:start + len(block)] = torch.tensor(block)
            size = self.opts.image_size
            pixels = [torch.zeros((1, 3, size, size), dtype=self.vision_dtype)]
        batch: dict[str, Any] = {"input_ids": ids, "attention_mask": mask}
        if any(it["labels"] is not None for it in items):
            batch["labels"] = labels
        if pixels:
            batch["pixel_values"] = torch.cat(pixels)
        return batch

    # -- training and generation ----------------------------------------------------------------

    @staticmethod
    def loss(model, batch: dict[str, Any]) -> torch.Tensor:
        """Mean next-token cross-entropy over the answer tokens (the model's own loss).

        Logits are computed only from the first supervised position on (``logits_to_keep``):
        the prompt's logits are never needed, and over a 150k vocabulary they are the largest
        activation of a step (8192 tokens x 4 sequences x 151,674 x 10 bytes in bf16 + fp32
        loss copy + its gradient = ~50 GB per GPU; the answers are a few hundred tokens).

        Args:
            model: the (wrapped) InternVL model.
            batch (dict): ``input_ids`` (B, L), ``attention_mask`` (B, L), ``labels`` (B, L)
                with -100 on unsupervised tokens, optional ``pixel_values`` (N, 3, S, S).

        Returns:
            torch.Tensor: the scalar loss.
        """
        labels = batch["labels"]
        supervised = (labels != -100).any(dim=0).nonzero()
        width = labels.shape[1]
        first = max(0, int(supervised[0]) - 1) if len(supervised) else width - 1
        inputs = {k: v for k, v in batch.items() if k != "labels"}
        if "pixel_values" in inputs:  # DeepSpeed casts the weights to bf16 itself, no autocast
            weight_dtype = next(p.dtype for p in model.parameters() if p.is_floating_point())
            inputs["pixel_values"] = inputs["pixel_values"].to(weight_dtype)
        logits = model(**inputs, logits_to_keep=width - first).logits  # (B, L - first, V)
        # position p predicts token p + 1: logits first..L-2 against labels first+1..L-1
        return torch.nn.functional.cross_entropy(
            logits[:, :-1].float().reshape(-1, logits.shape[-1]),
            labels[:, first + 1:].reshape(-1), ignore_index=-100)

    @torch.no_grad()
    def generate(self, records: list[dict], max_new_tokens: int = 512, do_sample: bool = False,
                 temperature: float = 1.0, num_return_sequences: int = 1,
                 device: str | torch.device = "cpu", seed: int | None = None) -> list[list[str]]:
        """Generated answer texts, ``num_return_sequences`` per record.

        ``seed`` seeds the sampler (``generate`` draws from torch's global generators, CPU and
        CUDA): the same records, seed and settings give the same samples.
        """
        items = [self.encode(r, with_target=False) for r in records]
        batch = {k: v.to(device) for k, v in self.collate(items, left_pad=True).items()}
        self.model.eval()
        if seed is not None:
            torch.manual_seed(seed)  # seeds every CUDA device too
        out = self.model.generate(**batch, max_new_tokens=max_new_tokens, do_sample=do_sample,
                                  temperature=temperature if do_sample else None,
                                  top_p=None, top_k=None,
                                  num_return_sequences=num_return_sequences, use_cache=True,
                                  pad_token_id=self.pad_id, eos_token_id=self.im_end_id)
        new = out[:, batch["input_ids"].shape[1]:]
        texts = self.tokenizer.batch_decode(new, skip_special_tokens=True)
        return [texts[i * num_return_sequences:(i + 1) * num_return_sequences]
                for i in range(len(records))]


def prepare_for_training(model, opts: InternVLOptions):
    """LoRA or full fine-tuning, frozen vision tower if asked, gradient checkpointing."""
    if opts.freeze_vision:
        for name, p in model.named_parameters():
            if "vision_tower" in name:
                p.requires_grad_(False)
    if opts.gradient_checkpointing:
        model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
        model.config.use_cache = False
    if opts.method == "lora":
        from peft import LoraConfig, get_peft_model

        targets = "|".join(opts.lora_target_modules)
        lora = LoraConfig(r=opts.lora_r, lora_alpha=opts.lora_alpha,
                          lora_dropout=opts.lora_dropout,
                          target_modules=rf".*language_model.*\.({targets})")
        model = get_peft_model(model, lora)
    return model


# Files of a model folder that belong to its processor (image processor, chat template, ...),
# copied from the base folder so that the fine-tuned folder loads on its own.
_PROCESSOR_SUFFIXES = (".json", ".jinja", ".txt", ".model", ".tiktoken")
_NOT_PROCESSOR = ("config.json", "generation_config.json", "gala.json", "adapter_config.json")


def copy_processor_files(base: str | Path, out_dir: str | Path) -> list[str]:
    """Copy the processor / chat-template files of ``base`` that ``out_dir`` lacks.

    Args:
        base (str | Path): the base model folder (``finetune.internvl.model_path``).
        out_dir (str | Path): the saved model folder.

    Returns:
        list[str]: the names copied (weights, their index and the model config never are).
    """
    import shutil

    base, out_dir = Path(base), Path(out_dir)
    copied = []
    for f in sorted(base.iterdir()) if base.is_dir() else []:
        if (f.is_file() and f.name.endswith(_PROCESSOR_SUFFIXES) and f.name not in _NOT_PROCESSOR
                and ".safetensors" not in f.name and not f.name.startswith("pytorch_model")
                and not (out_dir / f.name).exists()):
            shutil.copyfile(f, out_dir / f.name)
            copied.append(f.name)
    return copied


def save_pretrained(acc, model, tokenizer, out_dir: str | Path, extra: dict,
                    base_path: str | Path | None = None) -> None:
    """Final weights (gathered under ZeRO-3) + tokenizer + the base folder's processor files
    (image processor, chat template) + a gala.json of how they were made."""
    out_dir = Path(out_dir)
    unwrapped = acc.unwrap_model(model)
    state = acc.get_state_dict(model)
    if acc.is_main_process:
        unwrapped.save_pretrained(str(out_dir), state_dict=state, safe_serialization=True,
                                  is_main_process=True)
        tokenizer.save_pretrained(str(out_dir))
        if base_path is not None:
            copy_processor_files(base_path, out_dir)
        (out_dir / "gala.json").write_text(json.dumps({"backend": "internvl", **extra},
                                                      indent=2, sort_keys=True) + "\n")
    acc.wait_for_everyone()


def load_finetuned(model_dir: str | Path, dtype: torch.dtype = torch.bfloat16):
    """The finetune stage's output: a full model folder, or a LoRA adapter over its base."""
    model_dir = Path(model_dir)
    meta_path = model_dir / "gala.json"
    if not meta_path.exists():
        raise GalaError("no finetuned InternVL here (gala.json missing); run `dvc repro "
                        "finetune` with finetune=internvl", path=model_dir)
    meta = json.loads(meta_path.read_text())
    if meta.get("method") == "lora":
        from peft import PeftModel
        from transformers import AutoTokenizer

        base, _ = load_model(meta["base_model"], dtype)
        model = PeftModel.from_pretrained(base, str(model_dir)).merge_and_unload()
        tokenizer = AutoTokenizer.from_pretrained(str(model_dir), local_files_only=True)
        return model, tokenizer, meta
    model, tokenizer = load_model(model_dir, dtype)
    return model, tokenizer, meta


# ------------------------------------------------------------- random configs (tests, smoke)


SPECIAL_TOKENS = ["<unk>", "<pad>", "<|im_start|>", "<|im_end|>", "<img>", "</img>",
                  "<IMG_CONTEXT>"]


def build_word_tokenizer(texts: list[str]):
    """A word-level tokenizer built from ``texts`` (no download), with InternVL's special tokens.

    For CPU proofs and the GPU smoke benchmark; real runs use the model folder's tokenizer.
    """
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    chat = [SYSTEM_PROMPT, "system user assistant"]
    words = sorted({w for t in list(texts) + chat for w in _split_words(t)})
    vocab = {tok: i for i, tok in enumerate(SPECIAL_TOKENS)}
    for w in words:
        vocab.setdefault(w, len(vocab))
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.WhitespaceSplit(),
                                                 pre_tokenizers.Punctuation()])
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="<unk>", pad_token="<pad>",
                                   eos_token="<|im_end|>",
                                   additional_special_tokens=SPECIAL_TOKENS[2:])
    return fast


def _split_spans(text: str, spans: list[tuple[str, int]]) -> list[tuple[str, int]]:
    """``text`` cut into pieces: the first occurrence of each span's text gets the span's
    priority, everything else priority 1; empty pieces are dropped."""
    pieces = [(text, 1)]
    for span, priority in spans:
        if not span.strip():
            continue
        out, found = [], False
        for piece, prio in pieces:
            k = piece.find(span) if prio == 1 and not found else -1
            if k < 0:
                out.append((piece, prio))
                continue
            found = True
            out += [(piece[:k], 1), (span, priority), (piece[k + len(span):], 1)]
        pieces = out
    return [(p, prio) for p, prio in pieces if p]


def _split_words(text: str) -> list[str]:
    import re

    return re.findall(r"\w+|[^\w\s]", text)


def random_config(vocab_size: int, image_token_id: int, size: str = "tiny"):
    """An InternVLConfig with random-init sizes: ``tiny`` (CPU tests, ~0.1M parameters) or
    ``mid`` (GPU smoke benchmark, ~0.5B: a 1024-wide vision tower and a 1536-wide, 16-layer
    Qwen2 language model)."""
    from transformers import InternVLConfig, InternVLVisionConfig, Qwen2Config

    if size == "tiny":
        vision = InternVLVisionConfig(hidden_size=32, num_hidden_layers=1, num_attention_heads=2,
                                      intermediate_size=64, image_size=56, patch_size=14)
        text = Qwen2Config(vocab_size=vocab_size, hidden_size=32, num_hidden_layers=2,
                           num_attention_heads=2, num_key_value_heads=1, intermediate_size=64,
                           max_position_embeddings=2048, tie_word_embeddings=False)
        image_size = 56
    elif size == "mid":
        vision = InternVLVisionConfig(hidden_size=1024, num_hidden_layers=12,
                                      num_attention_heads=16, intermediate_size=4096,
                                      image_size=448, patch_size=14)
        text = Qwen2Config(vocab_size=vocab_size, hidden_size=1536, num_hidden_layers=16,
                           num_attention_heads=12, num_key_value_heads=2, intermediate_size=8960,
                           max_position_embeddings=8192, tie_word_embeddings=False)
        image_size = 448
    else:
        raise ValueError(f"size must be tiny or mid, got {size!r}")
    seq = (image_size // 14) ** 2 // 4  # pixel shuffle with downsample_ratio 0.5
    return InternVLConfig(vision_config=vision, text_config=text, image_token_id=image_token_id,
                          image_seq_length=seq, downsample_ratio=0.5,
                          tie_word_embeddings=False), image_size


# ------------------------------------------------------------- throughput (finetune, smoke)

# dense bf16 peak per GPU, TFLOP/s (vendor figures, no sparsity): the MFU denominator
PEAK_BF16_TFLOPS = {"H200": 989.0, "H100": 989.0, "A100": 312.0, "L40S": 362.0, "A10": 125.0}


def peak_bf16_tflops(override: float | None = None) -> float | None:
    """This GPU's dense bf16 peak (``override`` first); None on CPU or an unlisted card."""
    if override:
        return override
    if not torch.cuda.is_available():
        return None
    name = torch.cuda.get_device_name()
    return next((v for k, v in PEAK_BF16_TFLOPS.items() if k in name), None)


def training_flops(n_lm: int, n_vision: int, tokens: float, patches: float,
                   freeze_vision: bool) -> float:
    """Model FLOPs of training on ``tokens`` language-model tokens and ``patches`` vision patches.

    6 N T for the trained language model over every token (image tokens included), plus
    6 N_v T_v for a trained vision tower or 2 N_v T_v (forward only) for a frozen one;
    gradient checkpointing's recomputation is not counted, as MFU's definition asks
    (Chowdhery et al. 2022, PaLM, appendix B).
    """
    return 6.0 * n_lm * tokens + (2.0 if freeze_vision else 6.0) * n_vision * patches


def throughput(model, items: list[dict], steps: int, global_batch: int, seconds: float,
               freeze_vision: bool, image_size: int, world: int = 1,
               peak_tflops: float | None = None) -> dict[str, Any]:
    """Tokens/s, MFU and peak GPU memory of a training run, from its encoded items.

    Args:
        model: the (unwrapped) InternVL model: its parameters split into vision tower and
            the rest.
        items: the encoded training items (:meth:`InternVLPlanner.encode`); their mean length
            and frames per sequence stand for every step's.
        steps: optimiser steps run; each consumes ``global_batch`` sequences.
        seconds: wall time of those steps (a whole-run figure includes checkpoint writes).
        world: processes (GPUs) that shared the work: MFU's peak is ``world`` GPUs'.

    Returns:
        ``{"tokens_per_s", "mfu_pct", "peak_gpu_gib"}`` (None where unknown: no GPU, an
        unlisted card, no step).
    """
    n_vision = sum(p.numel() for n, p in model.named_parameters() if "vision_tower" in n)
    n_lm = sum(p.numel() for p in model.parameters()) - n_vision
    if not items or steps <= 0 or seconds <= 0:
        return {"tokens_per_s": None, "mfu_pct": None, "peak_gpu_gib": None}
    tokens_per_seq = sum(len(it["input_ids"]) + len(it["answer"]) for it in items) / len(items)
    images_per_seq = sum(0 if it["pixel_values"] is None else it["pixel_values"].shape[0]
                         for it in items) / len(items)
    sequences = steps * global_batch
    flops = training_flops(n_lm, n_vision, sequences * tokens_per_seq,
                           sequences * images_per_seq * (image_size // 14) ** 2, freeze_vision)
    peak = peak_bf16_tflops(peak_tflops)
    cuda = torch.cuda.is_available()
    return {"tokens_per_s": round(sequences * tokens_per_seq / seconds),
            "mfu_pct": round(100 * flops / seconds / (peak * 1e12 * world), 1) if peak else None,
            "peak_gpu_gib": round(torch.cuda.max_memory_allocated() / 2**30, 2) if cuda
            else None}
