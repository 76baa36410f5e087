"""Stage finetune: data/sft/train.parquet -> the planner under data/finetune/ (tiny or internvl).

``finetune.launcher`` picks how it runs: ``null`` trains in this process (CPU default); a path
to an accelerate config (``conf/accelerate/*.yaml``) re-runs this stage's script under
``accelerate launch --config_file <it>`` (DDP / DeepSpeed ZeRO-1/3, one or several nodes), with
the node rank and the main node's address taken from the scheduler's environment.

Several nodes: DVC runs on node 0 only (concurrent DVC runs in one repository would race on its
lock, cache and outputs). The other nodes run ``python stages/finetune.py --worker``, which
waits for node 0's stage to publish its launch (``<out>/.launch.json``: the accelerate config and
the script arguments, written just before node 0's ``accelerate launch`` and removed after it),
then starts the same launch with its own node rank, so that every node joins one rendezvous.
Only the global main process writes the model, metrics and dvclive files, so the outputs land
once; the repository (and ``<out>/checkpoints``) must be on a file system all nodes share.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json
from gala_core.errors import ConfigError, GalaError
from gala_core.pipeline.common import summary

BACKENDS = ("tiny", "internvl")
LAUNCHED_ENV = "GALA_FINETUNE_LAUNCHED"
LAUNCH_FILE = ".launch.json"


def launcher_machines(launcher: str) -> int:
    """``num_machines`` of an accelerate config (1 when absent)."""
    import yaml

    with open(launcher) as f:
        return int((yaml.safe_load(f) or {}).get("num_machines") or 1)


def launcher_command(launcher: str, script_args: list[str], env: dict[str, str]) -> list[str]:
    """``accelerate launch`` command for a config file, with multi-node ranks from env."""
    if not Path(launcher).exists():
        raise ConfigError(f"finetune.launcher: accelerate config not found: {launcher} "
                          "(see conf/accelerate/)", path="params.yaml")
    cmd = [sys.executable, "-m", "accelerate.commands.launch", "--config_file", launcher]
    rank = env.get("GALA_MACHINE_RANK") or env.get("SLURM_NODEID") or env.get("NODE_RANK")
    main_ip = env.get("GALA_MAIN_IP") or env.get("MASTER_ADDR")
    if rank is not None:
        cmd += ["--machine_rank", str(rank)]
    if main_ip:
        cmd += ["--main_process_ip", main_ip]
    if env.get("MASTER_PORT"):
        cmd += ["--main_process_port", env["MASTER_PORT"]]
    return cmd + script_args


def finetune(params: dict[str, Any], sft_dir: str | Path, out_dir: str | Path,
             metrics_out: str | Path | None = None, script: str | None = None,
             script_args: list[str] | None = None, progress: bool = True,
             graphs: dict[str, str | Path] | None = None,
             tricl_checkpoint: str | Path | None = None, embed=None) -> dict:
    """Train the planner on ``sft_dir``'s train records into ``out_dir``.

    Args:
        graphs (dict, optional): Step 1's artifacts (objects, hyperedges, incidence, areas,
            scores, samples) and ``tricl_checkpoint`` tricl-encode's ``encoder.pt``: read only
            under ``finetune.joint.enabled`` (the tiny planner trained jointly with TriCL).
        embed (callable, optional): replaces E_θ for joint training's scene graphs (tests).
    """
    cfg = section(params, "finetune")
    backend = require(cfg, "backend", str, "finetune")
    if backend not in BACKENDS:
        raise ConfigError(f"finetune.backend must be one of {', '.join(BACKENDS)}, got "
                          f"{backend!r}", path="params.yaml")
    launcher = cfg.get("launcher")
    if launcher and not os.environ.get(LAUNCHED_ENV):
        return _launch(str(launcher), out_dir, script, script_args)

    _set_threads(cfg)
    train_path = Path(sft_dir) / "train.parquet"
    records = read_table(train_path, schema.SFT_RECORDS).to_pylist()
    usable = [r for r in records if r["target_plan"]]
    if not usable:
        raise GalaError("no training record with a gold plan; check dataset.root and the "
                        "prepare stage", path=train_path)
    t0 = time.perf_counter()
    if backend == "tiny":
        joint = _joint_inputs(cfg, graphs, tricl_checkpoint, embed)
        stats = _tiny(params, cfg, usable, train_path, Path(out_dir), progress, joint)
    else:
        stats = _internvl(params, cfg, usable, train_path, Path(out_dir), progress)
    # wall time is in the stage's resources metrics, not here: this file stays deterministic
    seconds = round(time.perf_counter() - t0, 1)
    stats["records"] = len(usable)
    stats["skipped_without_plan"] = len(records) - len(usable)
    stats["sft_truncated"] = sum(r["truncated"] for r in records)
    if stats.get("is_main", True):
        stats.pop("is_main", None)
        if metrics_out:
            write_json(stats, metrics_out)
        _summarise(backend, stats, seconds)
    return stats


def _set_threads(cfg: dict) -> None:
    """torch's threads for training: ``finetune.num_threads`` (0: torch's default). The text
    model keeps its own count for its own calls only (``embeddings.torch_threads``), so this
    is the number training runs on."""
    import torch

    threads = int(cfg.get("num_threads") or 0)
    if threads:
        torch.set_num_threads(threads)


def _launch(launcher: str, out_dir: str | Path, script: str | None,
            script_args: list[str] | None) -> dict:
    """Re-run this stage's script under ``accelerate launch`` (module docstring)."""
    if script is None:
        raise ConfigError("finetune.launcher is set but no script to relaunch was given")
    env = dict(os.environ, **{LAUNCHED_ENV: "1"})
    cmd = launcher_command(launcher, [script, *(script_args or [])], env)
    summary("finetune", "launching: " + " ".join(cmd))
    launch_file = Path(out_dir) / LAUNCH_FILE
    multi_node = launcher_machines(launcher) > 1
    if multi_node:  # the other nodes' `stages/finetune.py --worker` wait for this file
        write_json({"launcher": launcher, "script_args": list(script_args or []),
                    "created": time.time(), "pid": os.getpid()}, launch_file)
    try:
        rc = subprocess.call(cmd, env=env)
    finally:
        if multi_node:
            launch_file.unlink(missing_ok=True)
    if rc != 0:
        raise GalaError(f"accelerate launch exited with status {rc}; see the log above",
                        path=launcher)
    return {"launched": True}


def _summarise(backend: str, stats: dict, seconds: float) -> None:
    summary("finetune", f"{backend}: {stats['steps']} steps on {stats['records']} records "
                        f"(world {stats['world_size']}, accumulation "
                        f"{stats['gradient_accumulation']}"
                        + (f", {'/'.join(map(str, stats['train_threads']))} threads"
                           if stats.get("train_threads") else "")
                        + f"), loss {stats['first_loss']:.3f}"
                        f" -> {stats['final_loss']:.3f} in {seconds}s; "
                        f"{stats['truncated_targets']} targets truncated, "
                        f"{stats['sft_truncated']} SFT records truncated at sft-build"
                        + (f", {stats['frame_failures']} frames failed to load"
                           if stats.get("frame_failures") else "")
                        + _throughput_text(stats)
                        + (f"; resumed from {stats['resumed_from']}"
                           if stats.get("resumed_from") else ""))


def _throughput_text(stats: dict) -> str:
    """'; 1234 tokens/s, MFU 41.0 %, peak 60.1 GiB' with the parts measured (none on CPU)."""
    parts = [f"{stats['tokens_per_s']} tokens/s" if stats.get("tokens_per_s") else "",
             f"MFU {stats['mfu_pct']} %" if stats.get("mfu_pct") is not None else "",
             f"peak {stats['peak_gpu_gib']} GiB" if stats.get("peak_gpu_gib") is not None
             else ""]
    shown = ", ".join(p for p in parts if p)
    return f"; {shown}" if shown else ""


def run_worker(out_dir: str | Path, script: str, wait_s: float = 6 * 3600,
               poll_s: float = 5.0, env: dict[str, str] | None = None) -> int:
    """A non-main node of a multi-node finetune: wait for node 0's launch, then join it.

    Args:
        out_dir (str | Path): the stage's output folder (``--out``), shared with node 0.
        script (str): this stage's script (``stages/finetune.py``).
        wait_s (float): how long to wait for node 0's stage to reach its launch (default 6 h:
            node 0 runs the CPU stages before finetune first).
        poll_s (float): seconds between looks at the launch file.
        env (dict, optional): the environment (default ``os.environ``); its ``SLURM_NODEID`` /
            ``GALA_MACHINE_RANK`` / ``NODE_RANK`` and ``MASTER_ADDR`` / ``GALA_MAIN_IP`` give
            this node's rank and the main node's address.

    Returns:
        int: the exit status of this node's ``accelerate launch``.
    """
    import json

    env = dict(os.environ if env is None else env)
    rank = env.get("GALA_MACHINE_RANK") or env.get("SLURM_NODEID") or env.get("NODE_RANK")
    if rank is None or str(rank) == "0":
        raise ConfigError("finetune --worker runs on the nodes other than node 0 (set "
                          "SLURM_NODEID or GALA_MACHINE_RANK); node 0 runs `dvc exp run`")
    launch_file = Path(out_dir) / LAUNCH_FILE
    started = time.time()
    summary("finetune", f"worker (machine rank {rank}): waiting for {launch_file}")
    while True:
        if launch_file.exists():
            try:
                launch = json.loads(launch_file.read_text())
            except (OSError, ValueError):
                launch = None  # being written: look again
            # a file older than this worker is a crashed run's leftover (60 s clock slack)
            if launch is not None and float(launch.get("created", 0)) >= started - 60:
                break
        if time.time() - started > wait_s:
            raise GalaError(f"no launch from node 0 within {wait_s:.0f}s (did its `dvc exp "
                            "run` reach the finetune stage?)", path=launch_file)
        time.sleep(poll_s)
    env[LAUNCHED_ENV] = "1"
    cmd = launcher_command(launch["launcher"], [script, *launch["script_args"]], env)
    summary("finetune", "worker launching: " + " ".join(cmd))
    rc = subprocess.call(cmd, env=env)
    if rc != 0:
        raise GalaError(f"accelerate launch exited with status {rc} on machine rank {rank}; "
                        "see the log above", path=launch["launcher"])
    return rc


def _digest(train_path: Path, modules: list) -> dict:
    """What a checkpoint must match to be resumed: the training file's bytes and the code that
    turns its records into a loss (a checkpoint from other data or other code is never
    resumed). The file, not its records re-serialised: the same bytes in ~0.1 s, not ~2 s."""
    import hashlib

    from gala_core.planning.feature_cache import file_sha256

    code = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in modules)).hexdigest()
    return {"records": file_sha256(train_path)[:16], "code": code[:16]}


def _train_args(cfg: dict):
    from gala_core.planning.train import TrainArgs

    return TrainArgs.from_params(cfg)


def _result_stats(result: dict) -> dict:
    losses = result["losses"] or [float("nan")]
    return {"steps": result["steps"], "first_loss": round(losses[0], 6),
            "final_loss": round(losses[-1], 6), "world_size": result["world_size"],
            "gradient_accumulation": result["gradient_accumulation"],
            "per_device_batch_size": result["per_device_batch_size"],
            "resumed_from": result["resumed_from"],
            "is_main": result["accelerator"].is_main_process}


def _joint_inputs(cfg: dict, graphs: dict | None, checkpoint, embed) -> dict | None:
    """What joint training reads (``finetune.joint``), or None when it is off."""
    from gala_core.planning.joint import JointParams

    p = JointParams.from_params(section(cfg, "joint"))
    if not p.enabled:
        return None
    if not graphs or checkpoint is None:
        raise ConfigError("finetune.joint.enabled needs Step 1's artifacts and tricl-encode's "
                          "encoder.pt (stages/finetune.py --objects ... --tricl-encoder)",
                          path="params.yaml")
    return {"params": p, "graphs": graphs, "checkpoint": checkpoint, "embed": embed}


def _tiny(params: dict, cfg: dict, records: list[dict], train_path: Path, out_dir: Path,
          progress: bool, joint: dict | None = None) -> dict:
    import torch
    from accelerate.utils import set_seed

    from gala_core.planning import tiny
    from gala_core.planning import train as train_module
    from gala_core.planning.feature_cache import cached_featurise
    from gala_core.planning.train import train

    args = _train_args(cfg)
    # TriCL's projected outputs reach the planner as mention features, as wide as the records'
    tcfg = replace(tiny.TinyConfig.from_params(section(cfg, "tiny")),
                   tricl_dim=tiny.tricl_width(records))
    set_seed(args.seed)
    t_feat = time.perf_counter()
    examples, cached = cached_featurise(train_path, records, tcfg,
                                        lambda: tiny.text_encoder(tcfg.text_encoder),
                                        progress=progress)
    summary("finetune", f"{len(examples)} examples featurised in "
                        f"{time.perf_counter() - t_feat:.1f}s"
                        + (" (read from the feature cache)" if cached else ""))
    routes: dict[str, int] = {}
    for e in examples:
        for k, v in e.routes.items():
            routes[k] = routes.get(k, 0) + v
    set_seed(args.seed)
    model = tiny.TinyPlanner(tcfg)
    model.fit_tricl_scale(examples)  # standardise: statistics of the training mentions
    knowledge = records[0]["knowledge"]
    threads_seen: set[int] = set()  # torch's thread count at each step: the setting, checked
    dataset, collate, hash_extra = examples, tiny.collate, {}
    if joint is not None:  # the planner over a live TriCL encoder (gala_core/planning/joint.py)
        from gala_core.planning import joint as joint_module
        from gala_core.planning.feature_cache import file_sha256

        model, dataset, scenes = joint_module.build(
            model, examples, records, joint["checkpoint"], joint["graphs"], joint["params"],
            args.seed, joint["embed"])
        collate = lambda items: joint_module.collate_items(items, scenes)  # noqa: E731
        hash_extra = {"joint": vars(joint["params"]),
                      "encoder": file_sha256(joint["checkpoint"])[:16],
                      **{f"graph_{k}": file_sha256(v)[:16]
                         for k, v in sorted(joint["graphs"].items())},
                      "joint_code": _digest(train_path, [joint_module])["code"]}
    lengths, slabs = _bucket_lengths(cfg, examples)
    result = train(model, dataset, collate, lambda m, b: m(b), args,
                   on_step=lambda step, loss: threads_seen.add(torch.get_num_threads()),
                   checkpoint_dir=out_dir / "checkpoints", live_dir=out_dir / "dvclive",
                   # the thread count decides the CPU model's bytes: a checkpoint of another
                   # count is never resumed (train() keys the bucketing itself)
                   hash_extra={"backend": "tiny", "tiny": vars(tcfg), "knowledge": knowledge,
                               "threads": torch.get_num_threads(),
                               **_digest(train_path, [tiny, train_module]), **hash_extra},
                   progress=progress, lengths=lengths, slabs=slabs)
    stats = _result_stats(result)
    planner = result["model"].planner if joint is not None else result["model"]
    stats["train_threads"] = sorted(threads_seen)
    stats["truncated_targets"] = sum(e.truncated for e in examples)
    stats["argument_routes"] = dict(sorted(routes.items()))
    stats["parameters"] = sum(p.numel() for p in planner.parameters())
    if joint is not None:  # the last micro-batch's two terms: what the total is made of
        stats["joint"] = {"tricl_weight": joint["params"].tricl_weight,
                          "encoder_parameters": sum(
                              p.numel() for p in result["model"].joint.parameters()),
                          "last_terms": {k: round(v, 6) for k, v in
                                         sorted(result["model"].last_terms.items())}}
    if stats["is_main"]:
        from gala_core.planning.joint import JOINT_META, JOINT_WEIGHTS, save_joint

        model_dir = out_dir / "model"
        tiny.save_model(planner, model_dir,
                        {"knowledge": knowledge, "steps": result["steps"],
                         "target": require(section(params, "sft"), "target", str, "sft")})
        if joint is not None:
            save_joint(result["model"].joint, model_dir, joint["params"])
        else:  # a jointly trained encoder of an earlier run must not outlive its planner
            for name in (JOINT_WEIGHTS, JOINT_META):
                (model_dir / name).unlink(missing_ok=True)
    return stats


BUCKETS = ("target", "encoder", "grid")
#: ``bucket: grid``: a group of 8 batches in slabs of 2 batches of similar encoder length, each
#: slab cut by plan length (``encoder``'s batches pad ALFRED's plans to 27 tokens for 16 real
#: ones; a one-off cost estimate gave grid ~3 % fewer padded FLOPs)
GRID_SLABS = 4


def _bucket_lengths(cfg: dict, examples: list) -> tuple[list, int]:
    """Sort keys of the length bucketing (``finetune.bucket``) and their slab count: plan
    length; encoder length (task tokens + mentions) then plan length; or both at once
    (``grid``: :func:`gala_core.planning.train.epoch_batches` with slabs)."""
    bucket = require(cfg, "bucket", str, "finetune")
    if bucket not in BUCKETS:
        raise ConfigError(f"finetune.bucket must be one of {', '.join(BUCKETS)}, got "
                          f"{bucket!r}", path="params.yaml")
    if bucket == "target":
        return [len(e.target) for e in examples], 1
    keys = [(len(e.task) + len(e.mentions), len(e.target)) for e in examples]
    return keys, (GRID_SLABS if bucket == "grid" else 1)


def _internvl(params: dict, cfg: dict, records: list[dict], train_path: Path, out_dir: Path,
              progress: bool) -> dict:
    import torch
    from accelerate.utils import set_seed

    from gala_core.planning import internvl as ivl
    from gala_core.planning import train as train_module
    from gala_core.planning.train import make_accelerator, train

    args = _train_args(cfg)
    opts = ivl.InternVLOptions.from_params(cfg.get("internvl") or {})
    if opts.method == "lora":
        args.lr = opts.lora_lr  # LoRA has its own learning rate (finetune.internvl.lora_lr)
    ivl.check_model_path(opts.model_path)
    set_seed(args.seed)
    acc = make_accelerator(args)
    deepspeed = getattr(acc.state, "deepspeed_plugin", None) is not None
    dtype = ivl.weights_dtype(opts.method, args.mixed_precision, deepspeed)
    model, tokenizer = ivl.load_model(opts.model_path, dtype, opts.attn_implementation)
    planner = ivl.InternVLPlanner(model, tokenizer, opts,
                                  image_root=require(section(params, "dataset"), "root", str, "dataset"))
    model = ivl.prepare_for_training(model, opts)
    items = [planner.encode(r) for r in records]
    frame_problems = [p for it in items for p in it["problems"] if p.startswith("frame")]
    if torch.cuda.is_available():
        torch.cuda.reset_peak_memory_stats()
    t_train = time.perf_counter()
    result = train(model, items, planner.collate, planner.loss, args,
                   checkpoint_dir=out_dir / "checkpoints", live_dir=out_dir / "dvclive",
                   hash_extra={"backend": "internvl", "internvl": vars(opts),
                               **_digest(train_path, [ivl, train_module])},
                   accelerator=acc, progress=progress)
    train_s = time.perf_counter() - t_train
    stats = _result_stats(result)
    # a resumed run's wall time covers only its own steps: no honest per-run rate from it
    stats.update(ivl.throughput(planner.model, items, result["steps"], args.global_batch_size,
                                train_s, opts.freeze_vision, opts.image_size,
                                result["world_size"])
                 if result["resumed_from"] is None else
                 {"tokens_per_s": None, "mfu_pct": None, "peak_gpu_gib": None})
    stats["truncated_targets"] = sum(it["truncated"] for it in items)
    stats["frame_failures"] = len(frame_problems)
    if frame_problems:
        stats["first_frame_failure"] = frame_problems[0]
    ivl.save_pretrained(acc, result["wrapped"], tokenizer, out_dir / "model",
                        {"method": opts.method, "base_model": opts.model_path,
                         "steps": result["steps"]}, base_path=opts.model_path)
    stats["weights_dtype"] = str(dtype).removeprefix("torch.")
    stats["lr"] = args.lr
    stats["checkpoints_written"] = result["checkpoints_written"]
    return stats
