"""The training entry point shared by the planner backends: one loop, any number of processes.

The loop runs under ``accelerate`` (a plain ``python`` process is one CPU or GPU process;
``accelerate launch`` with a config from ``conf/accelerate/`` gives DDP, DeepSpeed ZeRO-3 or FSDP
on one or several nodes). Batching is explicit so that the same ``global_batch_size`` gives the
same optimisation whatever the world size: each optimiser step draws one global batch from a
seeded per-epoch permutation, process r takes the r-th shard, and splits it into
``gradient_accumulation`` micro-batches (derived: global / (per-device x world)). Gradients are
synchronised on the last micro-batch only. The Accelerator owns the accumulation count (an
accelerate config that sets ``gradient_accumulation_steps`` must agree with it, and DeepSpeed's
value is filled from it). Each micro-batch's mean loss is weighted by its share of the global
batch, so a short last batch (or a rank with empty micro-batches) still gives the gradient of the
mean loss over the examples it has, not one scaled down by the empty ones.

Checkpoints (``accelerator.save_state``: model, optimiser, scheduler and every RNG state, plus
``meta.json`` with the position in the data and a hash of the training config) are written every
``save_every_steps`` optimiser steps; ``resume: auto`` continues from the newest checkpoint whose
config hash matches, so an interrupted job on a cluster picks up where it stopped, and the next
step's loss is the one an uninterrupted run computes (a test checks it). Per-step loss and
learning rate go to dvclive (no timestamps, so a rerun writes the same files).
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from gala_core.errors import ConfigError

# keys of the finetune section that the stage and the backends read, not TrainArgs fields
FINETUNE_STAGE_KEYS = ("backend", "launcher", "num_threads", "bucket", "tiny", "internvl",
                       "joint")


@dataclass(kw_only=True)
class TrainArgs:
    epochs: int
    lr: float
    weight_decay: float
    warmup_ratio: float
    global_batch_size: int
    per_device_batch_size: int
    max_grad_norm: float
    seed: int
    save_every_steps: int  # 0: only at the end
    keep_checkpoints: int
    max_steps: int  # 0: epochs decide; >0 stops after that many optimiser steps
    mixed_precision: str  # no | bf16 | fp16
    resume: str  # auto | never

    @classmethod
    def from_params(cls, cfg: dict) -> "TrainArgs":
        from gala_core.config import params_from

        args = params_from(cls, cfg, "finetune", ignore=FINETUNE_STAGE_KEYS)
        if args.global_batch_size < 1 or args.per_device_batch_size < 1 or args.epochs < 1:
            raise ConfigError("finetune batch sizes and epochs must be >= 1", path="params.yaml")
        if args.resume not in ("auto", "never"):
            raise ConfigError(f"finetune.resume must be auto or never, got {args.resume!r}",
                              path="params.yaml")
        return args

    def config_hash(self, extra: dict) -> str:
        keep = {k: v for k, v in asdict(self).items() if k not in ("resume", "keep_checkpoints",
                                                                    "save_every_steps")}
        blob = json.dumps({"args": keep, "extra": extra}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def batch_layout(args: TrainArgs, world: int) -> tuple[int, int]:
    """(per-device micro-batch size, accumulation steps) for the global batch and world size.

    Refused when per-device x world x accumulation cannot make the global batch exactly (e.g.
    128 over 6 GPUs x 4): the loop would then feed micro-batches larger than
    ``per_device_batch_size`` (memory) and DeepSpeed would count another batch size.
    """
    per_device = max(1, min(args.per_device_batch_size, args.global_batch_size // world))
    accum = max(1, args.global_batch_size // (per_device * world))
    if per_device * world * accum != args.global_batch_size:
        raise ConfigError(f"finetune.global_batch_size {args.global_batch_size} is not "
                          f"per_device_batch_size {per_device} x {world} processes x an "
                          "accumulation count; pick sizes whose product is the global batch",
                          path="params.yaml")
    return per_device, accum


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int,
                  lengths: list | None = None, slabs: int = 1) -> list[list[int]]:
    """The epoch's global batches: a seeded permutation, optionally length-bucketed.

    ``lengths`` sorts each group of 8 batches; with ``slabs`` > 1 each length is a pair
    (first, second): the group is sorted by the first, cut into ``slabs`` slabs, and each slab
    sorted by the second, so a batch is close in both (an encoder and a decoder length).
    """
    g = torch.Generator().manual_seed(seed * 100003 + epoch)
    order = torch.randperm(n, generator=g).tolist()
    if lengths is None:
        return [order[i:i + batch_size] for i in range(0, n, batch_size)]
    group = 8 * batch_size
    batches = []
    for i in range(0, n, group):
        if slabs == 1:
            chunk = sorted(order[i:i + group], key=lambda j: (lengths[j], j))
        else:
            by_first = sorted(order[i:i + group], key=lambda j: (lengths[j][0], j))
            per = -(-len(by_first) // slabs)
            chunk = [j for s in range(0, len(by_first), per)
                     for j in sorted(by_first[s:s + per], key=lambda j: (lengths[j][1], j))]
        batches += [chunk[k:k + batch_size] for k in range(0, len(chunk), batch_size)]
    shuffle = torch.randperm(len(batches), generator=g).tolist()
    return [batches[k] for k in shuffle]


def _latest_checkpoint(ckpt_dir: Path, config_hash: str) -> tuple[Path, dict] | None:
    best = None
    for d in sorted(ckpt_dir.glob("step_*")):
        meta_path = d / "meta.json"
        if not meta_path.exists():
            continue
        meta = json.loads(meta_path.read_text())
        if meta.get("config_hash") == config_hash:
            best = (d, meta)
    return best


def train(model: torch.nn.Module, dataset: list[Any], collate: Callable[[list[Any]], dict],
          loss_fn: Callable[[torch.nn.Module, dict], torch.Tensor], args: TrainArgs, *,
          checkpoint_dir: str | Path, live_dir: str | Path | None, hash_extra: dict,
          accelerator=None, progress: bool = True, lengths: list | None = None,
          slabs: int = 1,
          on_step: Callable[[int, float], None] | None = None) -> dict:
    """Train ``model`` on ``dataset``; returns {steps, losses (per step), resumed_from, ...}.

    ``lengths`` (one per example) turns on length bucketing: each epoch's permutation is cut
    into groups of 8 global batches, each group sorted by length and cut into batches, and the
    batch order shuffled, so a batch pads to similar lengths (the same for any world size);
    ``slabs`` > 1 buckets by two lengths at once (:func:`epoch_batches`).
    ``model`` is unwrapped when it comes back (``accelerator.unwrap_model``) in the caller's
    object; the caller saves the final weights from the main process.
    """
    from tqdm import tqdm

    acc = accelerator or make_accelerator(args)
    world, rank = world_and_rank(acc)
    per_device, accum = batch_layout(args, world)
    if acc.gradient_accumulation_steps != accum:
        raise ConfigError(f"accelerator accumulates {acc.gradient_accumulation_steps} steps, "
                          f"the batch layout needs {accum}; build it with make_accelerator()")
    n = len(dataset)
    if n == 0:
        raise ConfigError("finetune: no training records (is the train split empty?)")
    steps_per_epoch = max(1, math.ceil(n / args.global_batch_size))
    total_steps = steps_per_epoch * args.epochs
    if args.max_steps:
        total_steps = min(total_steps, args.max_steps)
    plugin = getattr(acc.state, "deepspeed_plugin", None)
    # on a CPU, torch's fused AdamW: one kernel over all parameters instead of a loop of
    # per-tensor ops (the tiny planner's optimiser step: 1.7 ms against 4.9 ms); DeepSpeed and
    # GPUs keep their defaults
    fused = {"fused": True} if acc.device.type == "cpu" and plugin is None else {}
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad],
                                  lr=args.lr, weight_decay=args.weight_decay, **fused)
    warmup = int(args.warmup_ratio * total_steps)

    def schedule(step: int) -> float:  # linear warm-up, cosine decay (HF Trainer's default shape)
        if step < warmup:
            return (step + 1) / max(1, warmup)
        progress_ = (step - warmup) / max(1, total_steps - warmup)
        return 0.5 * (1 + math.cos(math.pi * min(1.0, progress_)))

    # The scheduler is stepped once per optimiser step by this loop, not by accelerate (which
    # would step it once per process), and checkpointed alongside the prepared objects.
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, schedule)
    if plugin is not None:  # no dataloader is prepared, so DeepSpeed cannot infer its "auto"
        configure_deepspeed(plugin.deepspeed_config, per_device, accum, args.max_grad_norm,
                            world)
    model, optimizer = acc.prepare(model, optimizer)
    acc.register_for_checkpointing(scheduler)
    ckpt_dir = Path(checkpoint_dir)
    # the batches decide the bytes: a checkpoint of another bucketing is never resumed
    bucketing = hashlib.sha256(json.dumps([lengths, slabs]).encode()).hexdigest()[:16]
    config_hash = args.config_hash({**hash_extra, "n": n, "bucketing": bucketing})
    step, resumed_from = 0, None
    found = _latest_checkpoint(ckpt_dir, config_hash) if args.resume == "auto" else None
    if found is not None:
        acc.load_state(str(found[0]))
        step, resumed_from = int(found[1]["step"]), str(found[0])
    elif acc.is_main_process and ckpt_dir.exists():
        shutil.rmtree(ckpt_dir)  # checkpoints of another config: never mixed with this run
    if acc.is_main_process:
        ckpt_dir.mkdir(parents=True, exist_ok=True)  # the stage declares it, even when empty
    acc.wait_for_everyone()

    live = None
    if live_dir is not None and acc.is_main_process:
        from dvclive import Live

        live = Live(str(live_dir), save_dvc_exp=False, dvcyaml=None, resume=found is not None)
    losses: list[float] = []
    checkpoints_written = 0
    if args.save_every_steps and args.save_every_steps >= total_steps and acc.is_main_process:
        print(f"finetune: save_every_steps={args.save_every_steps} >= the run's {total_steps} "
              "optimiser steps: no resumable checkpoint is written before the end",
              file=sys.stderr)
    bar = tqdm(total=total_steps, initial=step, desc="finetune", unit="step",
               disable=not (progress and acc.is_main_process))
    model.train()
    batches_of, batches = -1, []  # the epoch's batches, drawn once per epoch (not per step)
    while step < total_steps:
        epoch, in_epoch = divmod(step, steps_per_epoch)
        if epoch != batches_of:
            batches_of, batches = epoch, epoch_batches(n, args.global_batch_size, args.seed,
                                                       epoch, lengths, slabs)
        global_batch = batches[in_epoch]
        shard = global_batch[rank::world]
        # exactly `accum` micro-batches per step, so accelerate syncs on the last one; a rank
        # short of samples in the epoch's last batch runs zero-weighted ones
        micro = [shard[i * len(shard) // accum:(i + 1) * len(shard) // accum]
                 for i in range(accum)]
        step_loss = torch.zeros((), device=acc.device)
        for idx in micro:
            share = len(idx) / len(global_batch)  # this micro-batch's part of the global mean
            # accelerate divides by accum and DDP / DeepSpeed average over ranks: undo both
            scale = share * accum * world
            idx = idx or (shard[:1] or global_batch[:1])
            batch = {k: v.to(acc.device) if torch.is_tensor(v) else v
                     for k, v in collate([dataset[j] for j in idx]).items()}
            with acc.accumulate(model), acc.autocast():
                loss = loss_fn(model, batch)
                acc.backward(loss * scale)
                if acc.sync_gradients and args.max_grad_norm:
                    acc.clip_grad_norm_(model.parameters(), args.max_grad_norm)
                optimizer.step()
                optimizer.zero_grad(set_to_none=True)
            step_loss += loss.detach() * share
        scheduler.step()
        step += 1
        if world > 1:
            torch.distributed.all_reduce(step_loss)  # sum of the ranks' weighted shares
        mean_loss = float(step_loss)
        losses.append(mean_loss)
        if on_step:
            on_step(step, mean_loss)
        checkpoint_due = bool(args.save_every_steps and step % args.save_every_steps == 0
                              and step < total_steps)
        if live is not None:
            live.log_metric("train/loss", mean_loss, timestamp=False)
            live.log_metric("train/lr", float(scheduler.get_last_lr()[0]), timestamp=False)
            # each row is appended as logged; next_step's sync rereads every row written so
            # far (dvclive builds a Studio payload even with Studio off): quadratic in steps,
            # so the summary is rewritten at epoch ends, checkpoints and the last step only
            if step % steps_per_epoch == 0 or checkpoint_due or step == total_steps:
                live.next_step()
            else:
                live.step += 1
        bar.update(1)
        bar.set_postfix(loss=f"{mean_loss:.4f}")
        if checkpoint_due:
            _save_checkpoint(acc, ckpt_dir, step, steps_per_epoch, config_hash,
                             args.keep_checkpoints)
            checkpoints_written += 1
    bar.close()
    if live is not None:
        live.end()
    acc.wait_for_everyone()
    return {"steps": step, "losses": losses, "resumed_from": resumed_from,
            "world_size": world, "per_device_batch_size": per_device,
            "gradient_accumulation": accum, "steps_per_epoch": steps_per_epoch,
            "checkpoints_written": checkpoints_written, "model": acc.unwrap_model(model), "wrapped": model, "accelerator": acc}


ACCUM_ENV = "ACCELERATE_GRADIENT_ACCUMULATION_STEPS"
MIXED_PRECISION_ENV = "ACCELERATE_MIXED_PRECISION"


def make_accelerator(args: TrainArgs):
    """An Accelerator whose accumulation matches :func:`batch_layout` for this world size.

    ``accelerate launch`` exports an accelerate config's ``gradient_accumulation_steps`` and
    ``mixed_precision`` as environment variables, which ``Accelerator()`` prefers over its
    arguments: a number that disagrees with the batch layout, or a precision that disagrees with
    ``finetune.mixed_precision``, is refused here, naming both; ``auto`` (which ``Accelerator()``
    cannot parse) is dropped, since the layout decides.
    """
    import os

    from accelerate import Accelerator, PartialState

    # CPU with ACCELERATE_USE_CPU, or when there is no GPU: several CPU processes then join by
    # gloo. Without a GPU, a DeepSpeed launch still runs DeepSpeed (its CPU accelerator), unless
    # ACCELERATE_USE_CPU asks for plain CPU processes.
    deepspeed = os.environ.get("ACCELERATE_USE_DEEPSPEED", "").lower() == "true"
    forced_cpu = os.environ.get("ACCELERATE_USE_CPU", "").lower() in ("1", "true", "yes")
    cpu = forced_cpu or (not torch.cuda.is_available() and not deepspeed)
    state = PartialState(cpu=cpu)
    world = world_and_rank(state)[0]
    per_device, accum = batch_layout(args, world)
    env_accum = os.environ.get(ACCUM_ENV)
    if env_accum is not None and env_accum.strip().lower() == "auto":
        del os.environ[ACCUM_ENV]
    elif env_accum is not None and (not env_accum.strip().isdigit() or int(env_accum) != accum):
        raise ConfigError(f"the accelerate config sets gradient_accumulation_steps={env_accum}, "
                          f"but global_batch_size {args.global_batch_size} / (per_device_batch_"
                          f"size {per_device} x {world} processes) needs {accum}; remove the key "
                          "from the accelerate config (the trainer derives it)")
    env_mp = os.environ.get(MIXED_PRECISION_ENV)
    if env_mp is not None and env_mp.lower() != args.mixed_precision.lower():
        raise ConfigError(f"the accelerate config sets mixed_precision={env_mp}, finetune."
                          f"mixed_precision is {args.mixed_precision}; make them agree",
                          path="params.yaml")
    return Accelerator(cpu=cpu, mixed_precision=args.mixed_precision,
                       gradient_accumulation_steps=accum)


def world_and_rank(state) -> tuple[int, int]:
    """(world size, rank) of an Accelerator / PartialState, from torch.distributed when it is
    initialised (accelerate reports one process for DeepSpeed on CPU although DeepSpeed runs
    them all; on GPUs both agree)."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_world_size(), torch.distributed.get_rank()
    return state.num_processes, state.process_index


def configure_deepspeed(ds_config: dict, per_device: int, accum: int,
                        max_grad_norm: float, world: int = 1) -> dict:
    """Fill DeepSpeed's micro-batch, accumulation and clipping from the trainer's layout.

    No dataloader is prepared, so DeepSpeed cannot infer its ``auto`` values; a number the
    config already holds must equal the layout's (else DeepSpeed would step at another boundary
    than the loop), and gradient clipping is ``finetune.max_grad_norm`` (DeepSpeed clips, not
    the loop). ``train_batch_size`` = micro x accumulation x ``world`` (the global batch when
    it divides evenly).
    """
    for key, value in (("train_micro_batch_size_per_gpu", per_device),
                       ("gradient_accumulation_steps", accum),
                       ("train_batch_size", per_device * accum * world)):
        have = ds_config.get(key, "auto")
        if have != "auto" and int(have) != value:
            raise ConfigError(f"DeepSpeed config {key}={have}, the trainer's batch layout needs "
                              f"{value}; set it to auto or remove it")
        ds_config[key] = value
    ds_config["gradient_clipping"] = float(max_grad_norm or 0.0)
    return ds_config


def _save_checkpoint(acc, ckpt_dir: Path, step: int, steps_per_epoch: int, config_hash: str,
                     keep: int) -> None:
    target = ckpt_dir / f"step_{step:07d}"
    acc.save_state(str(target))
    if acc.is_main_process:
        (target / "meta.json").write_text(json.dumps(
            {"step": step, "epoch": step // steps_per_epoch, "config_hash": config_hash},
            indent=2, sort_keys=True) + "\n")
        for old in sorted(ckpt_dir.glob("step_*"))[:-max(1, keep)]:
            shutil.rmtree(old, ignore_errors=True)
    acc.wait_for_everyone()


