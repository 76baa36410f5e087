"""The training loop under accelerate: 2 CPU processes follow 1, and resume is exact.

accelerate 1.x starts several CPU processes with ``--cpu`` only through ``mpirun``; without MPI,
``accelerate launch --multi_gpu --num_processes 2`` on a machine without GPUs (or with
``ACCELERATE_USE_CPU=true``) starts them through torchrun, and ``make_accelerator`` joins them
over gloo on the CPU. That is the command tested here (and ``conf/accelerate/cpu_2proc.yaml``).
"""

from __future__ import annotations

import json
import subprocess
import sys

import torch

from gala_core.planning import tiny
from gala_core.planning.train import epoch_batches, train
from tests.support.conf import tiny_config, train_args
from tests.support.paths import REPO_ROOT
from tests.test_planning import records

SCRIPT = str(REPO_ROOT / "tests" / "support" / "planning_train_script.py")


def test_two_cpu_processes_follow_the_single_process_loss(tmp_path, launch_env):
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    subprocess.run([sys.executable, SCRIPT, str(one), str(tmp_path / "c1"), "8", "0"],
                   check=True, env=launch_env(), cwd=REPO_ROOT, timeout=300)
    subprocess.run([sys.executable, "-m", "accelerate.commands.launch", "--multi_gpu",
                    "--num_processes", "2", "--num_machines", "1", "--mixed_precision", "no",
                    "--dynamo_backend", "no", "--main_process_port", "29517", SCRIPT,
                    str(two), str(tmp_path / "c2"), "8", "0"],
                   check=True, env=launch_env(), cwd=REPO_ROOT, timeout=300)
    single, multi = json.loads(one.read_text()), json.loads(two.read_text())
    assert (single["world"], multi["world"]) == (1, 2)
    assert multi["per_device"] * multi["world"] * multi["accum"] == 8
    a, b = torch.tensor(single["losses"]), torch.tensor(multi["losses"])
    assert len(a) == len(b) == 8
    assert a[-1] < 0.8 * a[0]  # it learns
    # each rank averages its own tokens, so the global mean differs slightly from one process's
    assert torch.allclose(a, b, rtol=0.05), (a, b)


def test_resuming_from_a_checkpoint_reproduces_the_next_step(tmp_path):
    torch.set_num_threads(1)
    cfg = tiny_config(d_model=32, heads=2, dropout=0.1, text_encoder="hashed")
    data = tiny.featurise(records(12), cfg, tiny.HashedText())

    def run(max_steps):
        torch.manual_seed(0)
        args = train_args(epochs=5, lr=3e-3, global_batch_size=4, per_device_batch_size=4,
                         max_steps=max_steps, save_every_steps=2)
        return train(tiny.TinyPlanner(cfg), data, tiny.collate, lambda m, b: m(b), args,
                     checkpoint_dir=tmp_path / "ck", live_dir=tmp_path / "live",
                     hash_extra={"k": 1}, progress=False)

    full = run(5)  # checkpoints at steps 2 and 4 (dropout on: RNG state matters)
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["step_0000002",
                                                                 "step_0000004"]
    resumed = run(5)
    assert resumed["resumed_from"].endswith("step_0000004")
    assert resumed["losses"] == full["losses"][4:]
    assert (tmp_path / "live" / "metrics.json").exists()


def test_length_buckets_cover_every_example_once():
    lengths = [i % 7 for i in range(50)]
    batches = epoch_batches(50, 4, 0, 3, lengths)
    flat = sorted(j for b in batches for j in b)
    assert flat == list(range(50)) and len(batches) == 13
    assert epoch_batches(50, 4, 0, 3, lengths) == batches
    assert epoch_batches(50, 4, 0, 4, lengths) != batches
