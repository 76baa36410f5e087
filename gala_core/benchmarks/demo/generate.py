"""Write a generated dataset root in the ActPlan-1K annotation layout.

``generate(out, n, seed)`` writes ``n`` instances (pairs of a normal and a counterfactual
variant; an odd ``n`` ends on a lone normal one):

    <out>/annotation/<scene>/<activity>/<v>/problem<v>.bddl
    <out>/annotation/<scene>/<activity>/<v>/task_description_<v>.txt
    <out>/annotation/<scene>/<activity>/<v>/sample_0/{00000.png, plan_gold_1.txt, plan_gold_2.txt}
    <out>/bleu-cls/data/activities.txt      activity<TAB>split
    <out>/manifest.json                     what was generated, with which seed
    <out>/README.md

which :mod:`gala_core.benchmarks.actplan1k.dataset` reads unchanged. Pair ``j`` uses template
``j mod T`` of a seeded order of the templates and lives in household ``j // 3`` (a household
hosts three activities); every random draw comes from a ``random.Random`` seeded with
``(seed, household)`` or ``(seed, pair)``, so instance ``j`` is the same whatever ``n`` is, and
the same seed writes identical bytes. The split is by activity template: a seeded order of the
templates puts 60 % in train, 20 % in val and 20 % in test, so test activities are never seen in
training, as in ActPlan-1K.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import tempfile
from pathlib import Path

from tqdm import tqdm

from gala_core.benchmarks.demo.frames import draw_frame
from gala_core.benchmarks.demo.planner import check_plan, find_plan, second_style
from gala_core.benchmarks.demo.scene import Household, ProblemBuilder
from gala_core.benchmarks.demo.templates import TEMPLATES, Template
from gala_core.data.bddl import parse_problem
from gala_core.errors import GalaError
from gala_core.evaluation.simulator import SimConfig

GENERATOR_VERSION = 2  # 2: twists only the scene shows, a second gold style that differs
ACTIVITIES_PER_HOUSEHOLD = 3
SPLIT_SHARES = (("train", 0.6), ("val", 0.2), ("test", 0.2))
VARIANTS = (0, 1)
README = """# Generated households (GaLa demo data)

Written by `gala demo-data` (gala_core/benchmarks/demo, generator version {version}) with seed {seed}:
{n} instances in the ActPlan-1K annotation layout, from procedurally built households and the
project's own activity templates. No ActPlan-1K text is included. Every gold plan
(`plan_gold_1.txt`, `plan_gold_2.txt`) was found by search over the project's simulator and
re-simulated: it executes fully and reaches the BDDL goal. Regenerate rather than edit.
"""


def _rng(*parts: object) -> random.Random:
    return random.Random(":".join(str(p) for p in ("gala-demo", *parts)))


def _digest(*parts: object) -> str:
    return hashlib.sha256(":".join(str(p) for p in parts).encode()).hexdigest()


def template_order(seed: int) -> list[Template]:
    return sorted(TEMPLATES, key=lambda t: _digest(seed, "order", t.activity))


def template_splits(seed: int) -> dict[str, str]:
    """activity -> train | val | test: a seeded order of the templates cut 60 / 20 / 20."""
    order = sorted(TEMPLATES, key=lambda t: _digest(seed, "split", t.activity))
    n = len(order)
    cut_train = round(SPLIT_SHARES[0][1] * n)
    cut_val = cut_train + max(1, round(SPLIT_SHARES[1][1] * n))
    return {t.activity: ("train" if i < cut_train else "val" if i < cut_val else "test")
            for i, t in enumerate(order)}


def build_instance(template: Template, house: Household, pair: int, variant: int,
                   seed: int, evaluation: SimConfig) -> dict:
    """One instance: BDDL text, task text, gold plans (checked), the parsed problem."""
    cf = variant == 1
    for attempt in range(4):
        b = ProblemBuilder(f"{template.activity}_{house.name}_{variant}")
        rng = _rng(seed, "pair", pair, attempt)
        b.add_household(house, list(template.rooms))
        task = template.build(b, rng, cf)
        side = _rng(seed, "pair", pair, attempt, "scene")
        b.add_distractors(side, set(b.objects.values()), side.randint(2, 5))
        for room in template.rooms:
            b.floor(room)
        agent_rng = _rng(seed, "pair", pair, attempt, "agent")
        agent = b.new("agent.n.01")
        b.fact("onfloor", agent, b.floors[agent_rng.choice(sorted(template.rooms))])
        text = b.to_bddl(task.goal)
        problem = parse_problem(text, source=f"{template.activity}/problem{variant}.bddl")
        plan = find_plan(problem, task.targets, tools=task.tools, clean_verb=task.clean_verb,
                         evaluation=evaluation)
        if plan is None:
            continue
        plan_2 = second_style(plan, problem, _rng(seed, "pair", pair, variant, "style"),
                              evaluation)
        if (check_plan(problem, plan, evaluation) is None
                and check_plan(problem, plan_2, evaluation) is None):
            return {"bddl": text, "task": task.description, "gold_1": plan, "gold_2": plan_2,
                    "problem": problem, "twist": task.twist, "twist_object": task.twist_object,
                    "twist_text": task.twist_text}
    raise GalaError(f"no gold plan found for {template.activity} (pair {pair}, variant "
                    f"{variant}, seed {seed}): a generator bug, please report it")


def instance_plan(n: int, seed: int) -> list[tuple[int, Template, int]]:
    """(pair, template, variant) of instances 0..n-1."""
    order = template_order(seed)
    return [(j // 2, order[(j // 2) % len(order)], VARIANTS[j % 2]) for j in range(n)]


def household(seed: int, index: int, order: list[Template]) -> Household:
    hosted = [order[j % len(order)] for j in range(index * ACTIVITIES_PER_HOUSEHOLD,
                                                   (index + 1) * ACTIVITIES_PER_HOUSEHOLD)]
    required: dict[str, set[str]] = {}
    for t in hosted:
        for room, cats in t.rooms.items():
            required.setdefault(room, set()).update(cats)
    return Household.build(f"demo_house_{index:05d}", _rng(seed, "house", index), required)


def generate(out: str | Path, n: int, seed: int = 0, *, evaluation: SimConfig,
             frames: bool = True, progress: bool = True) -> dict:
    """Write ``n`` instances under ``out`` (replaced atomically); return the manifest. Every
    gold plan executes and reaches its goal under ``evaluation`` (the evaluator's simulator
    config, ``evaluate.simulator``) and under the search's harsher rules."""
    if n < 1:
        raise GalaError(f"--n must be at least 1, got {n}")
    out = Path(out)
    if out.exists() and not _is_generated(out):
        raise GalaError("exists and is not a dataset written by gala demo-data (no manifest.json "
                        "of ours); choose a new folder or remove it first", path=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        manifest = _write(tmp, n, seed, frames, progress, evaluation)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            os.replace(out, old / "x")
            os.replace(tmp, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return manifest


def _is_generated(path: Path) -> bool:
    """An empty folder, or one holding our manifest: safe to replace."""
    if path.is_dir() and not any(path.iterdir()):
        return True
    try:
        info = json.loads((path / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(info, dict) and info.get("generator") == "gala demo-data"


def _write(root: Path, n: int, seed: int, frames: bool, progress: bool,
           evaluation: SimConfig) -> dict:
    order = template_order(seed)
    splits = template_splits(seed)
    houses: dict[int, Household] = {}
    counts = {"train": 0, "val": 0, "test": 0}
    steps = 0
    twists: dict[str, dict] = {}
    for pair, template, variant in tqdm(instance_plan(n, seed), desc="demo-data", unit="instance",
                                        disable=not progress):
        h = pair // ACTIVITIES_PER_HOUSEHOLD
        if h not in houses:
            houses = {h: household(seed, h, order)}  # pairs of one household are consecutive
        house = houses[h]
        inst = build_instance(template, house, pair, variant, seed, evaluation)
        vdir = root / "annotation" / house.name / template.activity / str(variant)
        sample = vdir / "sample_0"
        sample.mkdir(parents=True)
        (vdir / f"problem{variant}.bddl").write_text(inst["bddl"], encoding="utf-8")
        (vdir / f"task_description_{variant}.txt").write_text(inst["task"] + "\n",
                                                               encoding="utf-8")
        (sample / "plan_gold_1.txt").write_text("\n".join(inst["gold_1"]) + "\n", encoding="utf-8")
        (sample / "plan_gold_2.txt").write_text("\n".join(inst["gold_2"]) + "\n", encoding="utf-8")
        if frames:
            draw_frame(inst["problem"], sample / "00000.png")
        if inst["twist"]:
            twists[f"{house.name}/{template.activity}/{variant}"] = {
                "twist": inst["twist"], "object": inst["twist_object"], "text": inst["twist_text"]}
        counts[splits[template.activity]] += 1
        steps += len(inst["gold_1"])
    data = root / "bleu-cls" / "data"
    data.mkdir(parents=True)
    (data / "activities.txt").write_text(
        "".join(f"{a}\t{s}\n" for a, s in sorted(splits.items())), encoding="utf-8")
    manifest = {
        "generator": "gala demo-data",
        "version": GENERATOR_VERSION,
        "n": n,
        "seed": seed,
        "frames": frames,
        "instances_per_split": counts,
        "households": (n - 1) // (2 * ACTIVITIES_PER_HOUSEHOLD) + 1,
        "gold_steps": steps,
        "templates": {t.activity: {"kind": t.kind, "counterfactual": t.counterfactual,
                                   "split": splits[t.activity]} for t in TEMPLATES},
        "twists": twists,
    }
    (root / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n",
                                        encoding="utf-8")
    (root / "README.md").write_text(README.format(version=GENERATOR_VERSION, seed=seed, n=n),
                                    encoding="utf-8")
    return manifest
