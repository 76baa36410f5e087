"""CPU checks of what would stop or spoil the first InternVL3-8B run on a GPU node (issue 18).

Each test names the fault it guards against: a shipped accelerate config that cannot start, an
image-less micro-batch that desynchronises the ranks, truncation that breaks the chat or image
structure, empty micro-batches that shrink the gradient, bf16 weights that swallow AdamW updates,
a saved model folder that cannot be loaded alone, unseeded sampling, and unbounded generate
batches. Models are tiny random InternVLs built from a config (nothing downloaded).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from gala_core.errors import ConfigError
from gala_core.params import benchmark_params
from gala_core.planning import internvl as ivl
from gala_core.planning.train import TrainArgs, batch_layout, configure_deepspeed, train
from tests.support.conf import evaluate_cfg, internvl_options, train_args
from tests.support.launch import cpu_launch_env
from tests.support.paths import REPO_ROOT

ACCELERATE_CONFIGS = sorted((REPO_ROOT / "conf" / "accelerate").glob("*.yaml"))
FINETUNE_CONFIGS = {p.stem: yaml.safe_load(p.read_text())
                    for p in (REPO_ROOT / "conf" / "finetune").glob("*.yaml")}
MIXED_SCRIPT = str(REPO_ROOT / "tests" / "support" / "internvl_mixed_batch_script.py")


# ------------------------------------------------- accelerate configs, loaded as `launch` does


def launch_env(config: Path) -> tuple[dict[str, str], object]:
    """The environment ``accelerate launch --config_file CONFIG`` gives the training processes.

    accelerate's own code path: its argument parser, ``_validate_launch_command`` (which merges
    the config file into the arguments) and ``prepare_deepspeed_cmd_env`` /
    ``prepare_multi_gpu_env``, with the rank / address flags the finetune stage adds
    (``launcher_command``).
    """
    from accelerate.commands.launch import _validate_launch_command, launch_command_parser
    from accelerate.utils.launch import prepare_deepspeed_cmd_env, prepare_multi_gpu_env

    argv = ["--config_file", str(config), "--machine_rank", "0", "--main_process_ip",
            "127.0.0.1", "--main_process_port", "29599", "train.py"]
    args, defaults, mp_from_config = _validate_launch_command(
        launch_command_parser().parse_args(argv))
    if args.use_deepspeed:  # as accelerate.commands.launch.launch_command does
        fields = list(defaults.deepspeed_config.keys()) + (["mixed_precision"]
                                                           if mp_from_config else [])
        args.deepspeed_fields_from_accelerate_config = ",".join(fields)
        _, env = prepare_deepspeed_cmd_env(args)
    else:
        env = prepare_multi_gpu_env(args)
    return {k: v for k, v in env.items() if k.startswith("ACCELERATE_")}, args


def _world(args) -> int:
    return int(args.num_processes)


def test_the_internvl_recipe_launches_a_shipped_config():
    launcher = FINETUNE_CONFIGS["internvl"]["launcher"]
    assert (REPO_ROOT / launcher) in ACCELERATE_CONFIGS


@pytest.mark.parametrize("config", ACCELERATE_CONFIGS, ids=lambda p: p.stem)
def test_every_accelerate_config_builds_an_accelerator_from_its_launch_environment(config):
    """One CPU process with the config's exported variables builds the trainer's Accelerator
    with the accumulation the batch layout needs (the world size is the config's)."""
    env, args = launch_env(config)
    # Accelerator() calls int() on this variable before anything else (`auto` crashed every rank)
    accum_env = env.get("ACCELERATE_GRADIENT_ACCUMULATION_STEPS")
    assert accum_env is None or accum_env.isdigit(), accum_env
    mixed = env["ACCELERATE_MIXED_PRECISION"]
    recipe = FINETUNE_CONFIGS["internvl"] if mixed == "bf16" else FINETUNE_CONFIGS["tiny"]
    train_args = TrainArgs.from_params({**recipe, "mixed_precision": mixed})
    per_device, accum = batch_layout(train_args, 1)  # one CPU process here
    code = ("import json\n"
            "from gala_core.planning.train import TrainArgs, make_accelerator\n"
            f"args = TrainArgs.from_params(json.loads({json.dumps(json.dumps({**recipe, 'mixed_precision': mixed}))}))\n"
            "acc = make_accelerator(args)\n"
            "print(json.dumps({'accum': acc.gradient_accumulation_steps,"
            " 'mixed': str(acc.mixed_precision)}))\n")
    proc_env = cpu_launch_env(**env, RANK="0", WORLD_SIZE="1", LOCAL_RANK="0", LOCAL_WORLD_SIZE="1",
                        MASTER_ADDR="127.0.0.1", MASTER_PORT="29598")
    out = subprocess.run([sys.executable, "-c", code], env=proc_env, cwd=REPO_ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {"accum": accum, "mixed": mixed}
    # and on the config's own world size the layout covers the global batch exactly
    per_device, accum = batch_layout(train_args, _world(args))
    assert per_device * _world(args) * accum == train_args.global_batch_size


@pytest.mark.parametrize("config", [c for c in ACCELERATE_CONFIGS
                                    if yaml.safe_load(c.read_text())["distributed_type"]
                                    == "DEEPSPEED"], ids=lambda p: p.stem)
def test_deepspeed_configs_parse_and_agree_with_the_trainer(config, monkeypatch):
    """DeepSpeedPlugin reads the launch environment as on a GPU node; the trainer then fills
    DeepSpeed's micro-batch, accumulation and clipping from its own layout."""
    from accelerate.utils import DeepSpeedPlugin

    env, args = launch_env(config)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert env.get("ACCELERATE_GRADIENT_ACCUMULATION_STEPS", "1").isdigit()
    plugin = DeepSpeedPlugin()
    recipe = TrainArgs.from_params(FINETUNE_CONFIGS["internvl"])
    per_device, accum = batch_layout(recipe, _world(args))
    ds = configure_deepspeed(plugin.deepspeed_config, per_device, accum, recipe.max_grad_norm,
                             _world(args))
    assert ds["train_batch_size"] == recipe.global_batch_size
    assert ds["gradient_accumulation_steps"] == accum
    assert ds["train_micro_batch_size_per_gpu"] == per_device
    assert ds["gradient_clipping"] == recipe.max_grad_norm
    assert ds["zero_optimization"]["stage"] == yaml.safe_load(
        config.read_text())["deepspeed_config"]["zero_stage"]


def test_an_accumulation_number_that_disagrees_is_refused_naming_both(monkeypatch):
    monkeypatch.setenv("ACCELERATE_GRADIENT_ACCUMULATION_STEPS", "3")
    monkeypatch.setenv("ACCELERATE_USE_CPU", "true")
    from gala_core.planning.train import make_accelerator

    with pytest.raises(ConfigError, match="gradient_accumulation_steps=3.*needs 4"):
        make_accelerator(train_args(global_batch_size=8, per_device_batch_size=2))
    with pytest.raises(ConfigError, match="DeepSpeed config gradient_accumulation_steps=2"):
        configure_deepspeed({"gradient_accumulation_steps": 2}, 1, 4, 1.0)


def test_a_global_batch_the_gpus_cannot_make_exactly_is_refused():
    recipe = TrainArgs.from_params(FINETUNE_CONFIGS["internvl"])
    assert batch_layout(recipe, 8) == (4, 4) and batch_layout(recipe, 16) == (4, 2)
    with pytest.raises(ConfigError, match="global_batch_size 128 is not per_device_batch_size 4"
                                          " x 6 processes"):
        batch_layout(recipe, 6)


def test_the_recipe_writes_resumable_checkpoints_and_launches_what_it_asks_for():
    recipe = FINETUNE_CONFIGS["internvl"]
    # even a train set of one global batch (1 step per epoch) gets >= 2 checkpoints
    assert 0 < recipe["save_every_steps"] * 2 <= recipe["epochs"]
    launcher = yaml.safe_load((REPO_ROOT / recipe["launcher"]).read_text())
    assert launcher["mixed_precision"] == recipe["mixed_precision"]
    assert recipe["internvl"]["lora_lr"] != recipe["lr"]


# ---------------------------------------------------------------- the tiny random InternVL


def _planner(tmp_path, texts, max_length=512, freeze_vision=False):
    from transformers import InternVLForConditionalGeneration

    tok = ivl.build_word_tokenizer(texts)
    cfg, size = ivl.random_config(len(tok), tok.convert_tokens_to_ids("<IMG_CONTEXT>"))
    torch.manual_seed(0)
    model = InternVLForConditionalGeneration(cfg)
    opts = internvl_options(image_size=size, max_length=max_length,
                               gradient_checkpointing=False, freeze_vision=freeze_vision)
    return ivl.InternVLPlanner(model, tok, opts, image_root=tmp_path)


def _record(sid, frames=(), task="Put the cookie in the basket.", knowledge="",
            target="walk_to(table)\ngrab(cookie)"):
    images = "".join("<image>\n" for _ in frames)
    prompt = f"{images}{task}\nG_k:\n{knowledge}\nWrite the plan."
    return {"sample_id": sid, "frames": list(frames), "task": task, "knowledge_xml": knowledge,
            "prompt": prompt, "target": target}


def test_a_micro_batch_without_images_still_runs_the_vision_tower_for_zero_gradient(tmp_path):
    recs = [_record("a"), _record("b", task="Wipe the table.")]
    planner = _planner(tmp_path, [r["prompt"] + " " + r["target"] for r in recs])
    items = [planner.encode(r) for r in recs]
    batch = planner.collate(items)
    assert batch["pixel_values"].shape == (1, 3, planner.opts.image_size, planner.opts.image_size)
    block = batch["input_ids"] == planner.image_token_id
    assert int(block.sum()) == planner.image_seq_length
    # the dummy block is padding: no attention, no label, after every real token of its row
    assert not bool(batch["attention_mask"][block].any())
    assert bool((batch["labels"][block] == -100).all())
    row = int(block.any(dim=1).nonzero()[0])
    first = int(block[row].nonzero()[0])
    assert int(batch["attention_mask"][row, first:].sum()) == 0
    model = planner.model
    loss = planner.loss(model, batch)
    # the answer-only logits give the model's own full-sequence loss
    assert torch.allclose(loss, model(**batch).loss, atol=1e-5)
    loss.backward()
    vision = [p for n, p in model.named_parameters() if "vision_tower" in n]
    assert vision and all(p.grad is not None for p in vision)
    assert all(float(p.grad.abs().max()) == 0.0 for p in vision)
    # and the loss is the one without the dummy image
    model.zero_grad()
    planner.feed_dummy_image = False
    plain = planner.collate(items)
    assert "pixel_values" not in plain
    assert torch.allclose(planner.loss(model, plain), loss, atol=1e-5)


def _mixed_run(tmp_path, *flags, port, env, config=None):
    """The mixed-batch script on 2 CPU processes: DDP over gloo, or DeepSpeed through a
    shipped config (DeepSpeed's CPU accelerator)."""
    launch = ["--multi_gpu", "--mixed_precision", "no"]
    if config is not None:  # the config as shipped: bf16, DeepSpeed's fp32 master weights
        env.pop("ACCELERATE_USE_CPU")
        launch = ["--config_file", str(REPO_ROOT / "conf" / "accelerate" / config)]
        flags = (*flags, "--bf16")
    return subprocess.run(
        [sys.executable, "-m", "accelerate.commands.launch", *launch, "--num_processes", "2",
         "--num_machines", "1", "--dynamo_backend", "no",
         "--main_process_port", str(port), MIXED_SCRIPT, str(tmp_path), *flags],
        env=env, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)


def _has_deepspeed() -> bool:
    import importlib.util

    return importlib.util.find_spec("deepspeed") is not None


@pytest.mark.parametrize("config", [
    None,
    pytest.param("zero1_single_node.yaml", marks=pytest.mark.skipif(
        not _has_deepspeed(), reason="deepspeed not installed (pip install -e '.[gpu]')")),
    pytest.param("zero3_single_node.yaml", marks=pytest.mark.skipif(
        not _has_deepspeed(), reason="deepspeed not installed (pip install -e '.[gpu]')"))],
    ids=["ddp", "zero1", "zero3"])
def test_two_ranks_train_a_mixed_batch_one_record_with_frames_one_without(tmp_path, config,
                                                                         launch_env):
    """2 CPU processes (DDP over gloo, or DeepSpeed ZeRO-1 / ZeRO-3 through the shipped
    configs, bf16 as shipped), full fine-tuning with the vision tower trainable, two steps: each rank trains once
    with its image and once without; no hang, no collective mismatch, the image-less rank's
    vision tower gets a zero local gradient, and the ranks agree on losses and weights."""
    port = {None: 29543, "zero1_single_node.yaml": 29547,
            "zero3_single_node.yaml": 29549}[config]
    run = _mixed_run(tmp_path, port=port, env=launch_env(), config=config)
    assert run.returncode == 0, run.stderr[-3000:]
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert [r["world"] for r in ranks] == [2, 2]
    assert ("DEEPSPEED" in ranks[0]["distributed_type"]) == (config is not None)
    assert ranks[0]["losses"] == ranks[1]["losses"] and len(ranks[0]["losses"]) == 2
    assert ranks[0]["vision_checksum"] == ranks[1]["vision_checksum"]
    for r in ranks:
        assert len(r["vision_grad_norm_per_step"]) == len(r["seen_image"]) == 2
        for had_image, norm in zip(r["seen_image"], r["vision_grad_norm_per_step"]):
            assert (norm > 0) if had_image else (norm == 0.0)
    # at every step one rank had the image and the other had none
    assert [a != b for a, b in zip(ranks[0]["seen_image"], ranks[1]["seen_image"])] == [True,
                                                                                      True]


def test_the_mixed_batch_run_fails_without_the_dummy_image(tmp_path, launch_env):
    """The check above can fail: without the dummy image the ranks' collectives go apart."""
    run = _mixed_run(tmp_path, "--no-dummy-image", port=29545, env=launch_env())
    assert run.returncode != 0
    assert not (tmp_path / "rank0.json").exists()


# ------------------------------------------------------------------------------ truncation


TASK_WORDS = [f"t{i}" for i in range(20)]
KNOWLEDGE_WORDS = [f"k{i}" for i in range(40)]
ANSWER_WORDS = [f"a{i}" for i in range(10)]


@settings(max_examples=40, deadline=None)
@given(n_frames=st.integers(0, 3), broken=st.lists(st.booleans(), min_size=3, max_size=3),
       task=st.lists(st.sampled_from(TASK_WORDS), min_size=1, max_size=30),
       knowledge=st.lists(st.sampled_from(KNOWLEDGE_WORDS), min_size=0, max_size=60),
       target=st.lists(st.sampled_from(ANSWER_WORDS), min_size=1, max_size=10),
       budget=st.integers(0, 120))
def test_truncation_keeps_every_image_token_and_the_chat_structure(
        truncation_planner, n_frames, broken, task, knowledge, target, budget):
    planner = truncation_planner
    frames = [("broken.png" if broken[i] else "frame.png") for i in range(n_frames)]
    rec = _record("p", frames, " ".join(task), " ".join(knowledge), " ".join(target))
    planner.opts.max_length = 100_000
    full = planner.encode(rec)
    n_loaded = sum(not b for b in broken[:n_frames])
    head = planner._ids(f"<|im_start|>system\n{ivl.SYSTEM_PROMPT}<|im_end|>\n<|im_start|>user\n")
    tail = planner._ids("<|im_end|>\n<|im_start|>assistant\n")
    floor = len(head) + len(tail) + n_loaded * (planner.image_seq_length + 2) + \
        len(full["answer"])
    planner.opts.max_length = floor + budget
    item = planner.encode(rec)
    ids, tok = item["input_ids"], planner.tokenizer
    # every loaded frame's block is whole: <img>, image_seq_length context tokens, </img>
    start, end = tok.convert_tokens_to_ids("<img>"), tok.convert_tokens_to_ids("</img>")
    assert ids.count(planner.image_token_id) == n_loaded * planner.image_seq_length
    assert ids.count(start) == ids.count(end) == n_loaded
    for k, t in enumerate(ids):
        if t == start:
            assert ids[k + 1:k + 1 + planner.image_seq_length] == \
                [planner.image_token_id] * planner.image_seq_length
            assert ids[k + 1 + planner.image_seq_length] == end
    # the chat structure (system turn, user header, end of turn, assistant header) is kept
    assert ids[:len(head)] == head and ids[-len(tail):] == tail
    # the answer is whole and the record fits
    assert item["answer"] == full["answer"]
    assert len(ids) + len(item["answer"]) <= planner.opts.max_length
    assert item["truncated"] == (len(full["input_ids"]) + len(full["answer"]) > floor + budget)
    # knowledge is cut from its tail, and the task only once no knowledge is left
    k_ids, t_ids = set(planner._ids(" ".join(KNOWLEDGE_WORDS))), set(planner._ids(
        " ".join(TASK_WORDS)))
    kept_k = [t for t in ids if t in k_ids]
    kept_t = [t for t in ids if t in t_ids]
    want_k, want_t = planner._ids(" ".join(knowledge)), planner._ids(" ".join(task))
    assert kept_k == want_k[:len(kept_k)] and kept_t == want_t[:len(kept_t)]
    if kept_k:
        assert kept_t == want_t


@pytest.fixture(scope="module")
def truncation_planner(tmp_path_factory):
    root = tmp_path_factory.mktemp("trunc")
    Image.new("RGB", (60, 60), (1, 2, 3)).save(root / "frame.png")
    (root / "broken.png").write_bytes(b"nope")
    words = TASK_WORDS + KNOWLEDGE_WORDS + ANSWER_WORDS
    return _planner(root, [" ".join(words) + " G_k : Write the plan ."])


def test_truncation_cuts_the_knowledge_tail_first_then_the_task(tmp_path):
    knowledge = " ".join(f"w{i}" for i in range(30))
    rec = _record("k", task="w31 w32 w33", knowledge=knowledge)
    planner = _planner(tmp_path, [rec["prompt"] + " " + rec["target"]])
    full = planner.encode(rec)
    planner.opts.max_length = len(full["input_ids"]) + len(full["answer"]) - 10
    cut = planner.encode(rec)
    text = planner.tokenizer.decode(cut["input_ids"]).split()
    assert "w31" in text and "w33" in text and "w19" in text and "w20" not in text
    assert cut["truncated"] and "user text truncated" in cut["problems"][-1]
    planner.opts.max_length = len(full["input_ids"]) + len(full["answer"]) - 32
    cut = planner.encode(rec)
    text = planner.tokenizer.decode(cut["input_ids"]).split()
    assert "w0" not in text and "w31" in text and "w32" not in text and "plan" in text


# -------------------------------------------------------- accumulation, dtype, save, sampling


def test_a_window_with_empty_micro_batches_gives_the_mean_gradient_of_its_examples(tmp_path):
    """3 examples in a window of 4 micro-batches (one empty): the step's gradient is the
    gradient of the mean loss over the 3 (before: 3/4 of it, the empty one counted)."""
    torch.manual_seed(0)
    xs, ys = torch.randn(19, 3), torch.randn(19)
    data = list(range(19))
    model = torch.nn.Linear(3, 1, bias=False)
    w0 = model.weight.detach().clone()
    grads = []
    model.weight.register_hook(lambda g: grads.append(g.clone()) or g)

    def loss_fn(m, batch):
        return ((m(batch["x"]).squeeze(-1) - batch["y"]) ** 2).mean()

    def collate(idx):
        return {"x": xs[idx], "y": ys[idx]}

    args = train_args(epochs=1, lr=0.0, global_batch_size=16, per_device_batch_size=4,
                     max_grad_norm=0.0, resume="never", warmup_ratio=0.0)
    result = train(model, data, collate, loss_fn, args, checkpoint_dir=tmp_path / "ck",
                   live_dir=None, hash_extra={}, progress=False)
    assert result["steps"] == 2 and result["gradient_accumulation"] == 4
    from gala_core.planning.train import epoch_batches

    last = epoch_batches(19, 16, 0, 0)[1]
    assert len(last) == 3 and len(grads) == 8
    step2 = sum(grads[4:8])  # what the 4 micro-batches accumulate into .grad
    w = w0.clone().requires_grad_(True)
    expected = torch.autograd.grad(((xs[last] @ w.T).squeeze(-1) - ys[last]).pow(2).mean(), w)[0]
    assert torch.allclose(step2, expected, atol=1e-6), (step2, expected)
    m_last = ((xs[last] @ w0.T).squeeze(-1) - ys[last]).pow(2).mean()
    assert result["losses"][1] == pytest.approx(float(m_last), rel=1e-5)


def test_full_fine_tuning_off_deepspeed_keeps_fp32_master_weights():
    assert ivl.weights_dtype("full", "bf16", deepspeed=False) == torch.float32
    assert ivl.weights_dtype("full", "bf16", deepspeed=True) == torch.bfloat16
    assert ivl.weights_dtype("lora", "bf16", deepspeed=False) == torch.bfloat16
    assert ivl.weights_dtype("full", "no", deepspeed=False) == torch.float32
    # why: an lr-2e-5 AdamW step (|update| ~ 2e-5) on weights of size ~0.5 rounds away in bf16
    torch.manual_seed(0)
    for dtype, changed_at_least, changed_at_most in ((torch.float32, 0.99, 1.0),
                                                     (torch.bfloat16, 0.0, 0.05)):
        w = torch.nn.Parameter((torch.rand(4096) * 0.5 + 0.25).to(dtype))
        before = w.detach().clone()
        opt = torch.optim.AdamW([w], lr=2e-5, weight_decay=0.0)
        w.grad = torch.randn_like(w)
        opt.step()
        share = float((w.detach() != before).float().mean())
        assert changed_at_least <= share <= changed_at_most, (dtype, share)


def test_the_saved_model_folder_loads_alone_with_processor_and_chat_template(tmp_path):
    from accelerate import Accelerator

    planner = _planner(tmp_path, ["Put the cookie in the basket . walk_to table grab"])
    base = tmp_path / "base"
    planner.model.save_pretrained(base)
    planner.tokenizer.save_pretrained(base)
    (base / "preprocessor_config.json").write_text('{"image_processor_type": "x"}')
    (base / "chat_template.jinja").write_text("{% for m in messages %}{{ m.content }}{% endfor %}")
    (base / "model.safetensors.index.json").write_text("{}")
    out = tmp_path / "model"
    ivl.save_pretrained(Accelerator(cpu=True), planner.model, planner.tokenizer, out,
                        {"method": "full", "base_model": str(base)}, base_path=base)
    names = {p.name for p in out.iterdir()}
    assert {"preprocessor_config.json", "chat_template.jinja", "gala.json",
            "config.json"} <= names
    assert "model.safetensors.index.json" not in names  # only the base's weights index
    model, tokenizer, meta = ivl.load_finetuned(out, torch.float32)
    assert meta["method"] == "full" and tokenizer.convert_tokens_to_ids("<IMG_CONTEXT>") == \
        planner.image_token_id


def test_sampling_is_seeded(tmp_path):
    recs = [_record("s")]
    planner = _planner(tmp_path, [recs[0]["prompt"] + " " + recs[0]["target"]])
    runs = [planner.generate(recs, max_new_tokens=8, do_sample=True, num_return_sequences=3,
                             seed=seed) for seed in (5, 5, 6)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_internvl_predict_chunks_records_times_candidates(tmp_path, monkeypatch):
    from gala_core.pipeline import predict as predict_stage

    planner = _planner(tmp_path, ["Put the cookie in the basket . walk_to table grab"])
    runner = predict_stage.InternVLRunner.__new__(predict_stage.InternVLRunner)
    runner.batch_size, runner.max_sequences = predict_stage.internvl_batching(
        {"internvl": {"batch_size": 4, "max_sequences": 3}})
    runner.planner, runner.device = planner, "cpu"
    sizes, seeds = [], []
    real = planner.generate

    def spy(items, *a, seed=None, **k):
        sizes.append(len(items))
        seeds.append(seed)
        return real(items, *a, seed=seed, **k)

    monkeypatch.setattr(planner, "generate", spy)
    items = [_record(f"r{i}") for i in range(4)] * 2  # 4 records x 2 candidates
    first = runner.run(items, 4, temperature=1.0, generator=torch.Generator().manual_seed(0))
    assert sizes == [3, 3, 2] and len(first) == 8 and len(set(seeds)) == 3
    again = runner.run(items, 4, temperature=1.0, generator=torch.Generator().manual_seed(0))
    assert [o[0] for o in again] == [o[0] for o in first]
    with pytest.raises(ConfigError, match="planner.internvl"):
        predict_stage.internvl_batching({"internvl": {"max_sequences": 0}})


# ---------------------------------------------------------- multi-node: DVC on node 0 only


def test_multi_node_finetune_runs_dvc_side_on_node_0_and_workers_join_it(tmp_path, launch_env):
    """Two 'nodes' on this machine (2 machines x 1 CPU process, gloo): node 0 runs the stage
    script as DVC would, node 1 runs `stages/finetune.py --worker`, which waits for node 0's
    launch and joins it. One model and one metrics file come out, trained by world size 2."""
    import socket

    from gala_core.data import schema
    from gala_core.data.io import write_table
    from tests.test_planning import records

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    launcher = tmp_path / "two_nodes.yaml"
    launcher.write_text(yaml.safe_dump({
        "compute_environment": "LOCAL_MACHINE", "distributed_type": "MULTI_GPU",
        "mixed_precision": "no", "num_machines": 2, "num_processes": 2, "machine_rank": 0,
        "main_process_port": port, "rdzv_backend": "static", "same_network": True,
        "main_training_function": "main", "use_cpu": False}))
    tiny_cfg = {**FINETUNE_CONFIGS["tiny"], "launcher": str(launcher), "epochs": 1,
                "global_batch_size": 4, "per_device_batch_size": 2, "num_threads": 1,
                "tiny": {**FINETUNE_CONFIGS["tiny"]["tiny"], "text_encoder": "hashed",
                         "d_model": 32, "heads": 2}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump({"finetune": tiny_cfg,
                                                          "sft": {"target": "gold_1"}}))
    write_table(records(8), tmp_path / "data" / "sft" / "train.parquet", schema.SFT_RECORDS)
    script = str(REPO_ROOT / "stages" / "finetune.py")
    args = ["--sft", "data/sft", "--out", "data/finetune", "--metrics", "m.json"]
    env = launch_env(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    env.pop("GALA_FINETUNE_LAUNCHED", None)
    worker = subprocess.Popen([sys.executable, script, "--worker", "--out", "data/finetune",
                               "--wait", "200"], cwd=tmp_path, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True,
                              env={**env, "GALA_MACHINE_RANK": "1"})
    try:
        main = subprocess.run([sys.executable, script, *args], cwd=tmp_path, text=True,
                              capture_output=True, env={**env, "GALA_MACHINE_RANK": "0"},
                              timeout=300)
        worker_log = worker.communicate(timeout=120)[0]
    finally:
        worker.kill()
    assert main.returncode == 0, main.stderr[-3000:]
    assert worker.returncode == 0, worker_log[-3000:]
    assert "--machine_rank 1" in worker_log and "waiting for" in worker_log
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert metrics["world_size"] == 2 and metrics["steps"] == 2
    assert (tmp_path / "data" / "finetune" / "model").is_dir()
    assert not (tmp_path / "data" / "finetune" / ".launch.json").exists()


def test_a_worker_on_node_0_is_refused(tmp_path):
    from gala_core.pipeline.finetune import run_worker

    with pytest.raises(ConfigError, match="node 0 runs `dvc exp run`"):
        run_worker(tmp_path, "stages/finetune.py", env={"SLURM_NODEID": "0"})


# ------------------------------------------- the finetune and predict stages, internvl backend


def test_internvl_stages_train_save_and_predict_on_cpu(tmp_path):
    """`finetune` and `predict` with finetune.backend=internvl on a tiny random model folder:
    full fine-tuning keeps fp32 weights off DeepSpeed, LoRA trains at lora_lr, the saved folder
    carries the processor files, and predict writes greedy + verified rows for every record."""
    from gala_core.data import schema
    from gala_core.data.io import read_table, write_table
    from gala_core.pipeline.finetune import finetune
    from gala_core.pipeline.predict import predict
    from gala_core.planning.records import build_record
    from tests.test_planning import OBJECTS, SFT_CFG, XML, sample

    Image.new("RGB", (64, 64), (200, 100, 0)).save(tmp_path / "f.png")
    recs = {split: [build_record(sample(f"s/{split}{i}/0/sample_0", split,
                                        frames=["f.png"] if i % 2 else []), OBJECTS, XML, SFT_CFG)
                    for i in range(n)] for split, n in (("train", 4), ("val", 2))}
    for split, rows in recs.items():
        write_table(rows, tmp_path / "sft" / f"{split}.parquet", schema.SFT_RECORDS)
    write_table([{**o, "sample_id": r["sample_id"], "frame": None, "bbox": None, "x": 0.0,
                  "y": 0.0, "z": None, "score": 1.0, "backend": "scene_graph"}
                 for r in recs["val"] for o in OBJECTS], tmp_path / "objects.parquet",
                schema.OBJECTS)
    planner = _planner(tmp_path, [r["prompt"] + " " + r["target"] for r in recs["train"]])
    base = tmp_path / "base"
    planner.model.save_pretrained(base)
    planner.tokenizer.save_pretrained(base)
    (base / "chat_template.jinja").write_text("{{ messages }}")
    internvl = {"model_path": str(base), "image_size": planner.opts.image_size,
                "max_length": 512, "gradient_checkpointing": False, "freeze_vision": True,
                "lora_r": 2, "lora_alpha": 4, "lora_target_modules": ["q_proj", "v_proj"]}
    params = {"dataset": {**benchmark_params("actplan1k")["dataset"], "root": str(tmp_path)},
              "sft": {"target": "gold_1"},
              "finetune": {**FINETUNE_CONFIGS["internvl"], "launcher": None, "epochs": 1,
                           "global_batch_size": 2, "per_device_batch_size": 1,
                           "mixed_precision": "no", "num_threads": 1, "save_every_steps": 1,
                           "internvl": {**FINETUNE_CONFIGS["internvl"]["internvl"],
                                        **internvl}},
              "planner": {"max_new_tokens": 4, "batch_size": 32, "num_candidates": 2,
                          "temperature": 1.0, "seed": 0,
                          "internvl": {"batch_size": 2, "max_sequences": 3}},
              "evaluate": evaluate_cfg()}
    stats = finetune(params, tmp_path / "sft", tmp_path / "ft", progress=False)
    assert stats["steps"] == 2 and stats["weights_dtype"] == "float32"
    assert stats["checkpoints_written"] == 1  # step 1 of 2 (the last step is the model)
    assert (tmp_path / "ft" / "model" / "chat_template.jinja").exists()
    out = predict(params, tmp_path / "sft", tmp_path / "objects.parquet",
                  tmp_path / "ft" / "model", tmp_path / "pred", progress=False)
    rows = read_table(tmp_path / "pred" / "val.parquet").to_pylist()
    assert out["splits"]["val"]["records"] == 2
    assert sorted((r["planner"], r["decoding"]) for r in rows) == sorted(
        [("internvl", "greedy")] * 2 + [("internvl", "verified")] * 2 + [
            ("retrieval", "nearest_task")] * 2)
    params["finetune"]["internvl"]["method"] = "lora"
    params["finetune"]["mixed_precision"] = "no"
    lora = finetune(params, tmp_path / "sft", tmp_path / "ft_lora", progress=False)
    assert lora["lr"] == params["finetune"]["internvl"]["lora_lr"] != params["finetune"]["lr"]
    assert json.loads((tmp_path / "ft_lora" / "model" / "gala.json").read_text())["method"] == \
        "lora"
    out = predict(params, tmp_path / "sft", tmp_path / "objects.parquet",
                  tmp_path / "ft_lora" / "model", tmp_path / "pred_lora", progress=False)
    assert out["splits"]["val"]["records"] == 2


def test_the_gpu_smoke_script_runs_its_plain_phase_on_cpu():
    """The smoke script a GPU node runs (tiny size, one step): it must not be broken when the
    allocation comes. Its DeepSpeed phases need a GPU and are skipped here."""
    run = subprocess.run([sys.executable, str(REPO_ROOT / "measure" / "gpu_smoke_internvl.py"),
                          "--size", "tiny", "--steps", "1", "--warmup", "0", "--batch", "4",
                          "--micro-batch", "2", "--gen-sequences", "2", "--gen-tokens", "4"],
                         env=cpu_launch_env(), cwd=REPO_ROOT, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    plain = next(json.loads(line.split(" ", 1)[1]) for line in run.stdout.splitlines()
                 if line.startswith("[plain] {"))
    assert plain["ok"] and plain["weights_dtype"] == "float32"
    assert plain["text_only_micro_batches"] == 1 and plain["tokens_per_s"] > 0
    assert "[zero1] skipped" in run.stdout and "failed phases: none" in run.stdout


def test_the_readme_gpu_commands_compose_to_what_these_tests_check():
    """The README's GPU commands: their `-S` overrides compose (Hydra, as `dvc exp run` does)
    to the internvl recipe on ActPlan-1K with a shipped launcher; the multi-node one starts the
    worker this file tests, and the smoke script is the one tested above."""
    import re
    import shlex

    from gala_core.params import compose

    readme = (REPO_ROOT / "README.md").read_text()
    section = readme[readme.index("## Fine-tuning on a GPU cluster"):]
    block = section[section.index("```bash"):section.index("```", section.index("```bash") + 7)]
    runs = re.findall(r"dvc exp run ([^;\n]+)", block)
    assert len(runs) == 2
    for run in runs:
        words = shlex.split(run)
        overrides = [words[k + 1] for k, w in enumerate(words) if w == "-S"]
        params = compose(REPO_ROOT / "conf", overrides)
        assert list(params["benchmarks"]) == ["actplan1k"]
        assert params["finetune"]["backend"] == "internvl"
        assert (REPO_ROOT / params["finetune"]["launcher"]) in ACCELERATE_CONFIGS
    # the workers join the launch node 0's finetune@actplan1k publishes in its --out folder
    assert "python stages/finetune.py --worker --out data/actplan1k/finetune" in block
    assert "python measure/gpu_smoke_internvl.py" in block
    assert "python measure/gpu_smoke_ablation.py" in block
    # Table 2's grid on the GPU recipe: `gala ablations run`'s own arguments (--benchmark, -S)
    grid = shlex.split(re.search(r"gala ablations run ([^\n]+)", block).group(1))
    benchmarks = [grid[k + 1] for k, w in enumerate(grid) if w == "--benchmark"]
    overrides = [grid[k + 1] for k, w in enumerate(grid) if w == "-S"]
    params = compose(REPO_ROOT / "conf", [f"benchmark=[{','.join(benchmarks)}]", *overrides])
    assert list(params["benchmarks"]) == ["actplan1k"]
    assert params["finetune"]["backend"] == "internvl"
