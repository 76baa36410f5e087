"""Generated households: gold plans reach their goals, determinism, BDDL, splits, CLI, adapter."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gala_core.benchmarks.demo.generate import (
    build_instance,
    generate,
    household,
    instance_plan,
    template_order,
    template_splits,
)
from gala_core.benchmarks.demo.planner import STYLE_2_VERBS, check_plan
from gala_core.benchmarks.demo.templates import TEMPLATES
from gala_core.benchmarks.registry import load_dataset
from gala_core.cli import main
from gala_core.data.bddl import parse_problem
from gala_core.errors import DatasetError
from gala_core.evaluation.grounding import Grounder
from gala_core.evaluation.metrics import simulator_config
from gala_core.evaluation.simulator import SimConfig, simulate
from gala_core.params import conf_section
from tests.support.conf import evaluate_cfg, sim_config
from tests.support.paths import REPO_ROOT


def _evaluate_config() -> SimConfig:
    """The simulator exactly as the evaluate stage configures it from params.yaml."""
    import yaml

    params = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    return simulator_config(params["evaluate"])


DEMO_PREPARE = conf_section("benchmarks.demo.prepare")
CONFIGS = (_evaluate_config(), sim_config(closed_default="openable"),
           sim_config(hand_capacity=2, implicit_grab=False, clean_needs_tool=True,
                     strict_affordances=True))


def _instances(seed: int, pairs: range):
    order = template_order(seed)
    for pair in pairs:
        template = order[pair % len(order)]
        house = household(seed, pair // 3, order)
        yield template, [build_instance(template, house, pair, v, seed, sim_config()) for v in (0, 1)]


@pytest.mark.parametrize("seed", range(8))
def test_every_gold_plan_executes_fully_and_reaches_its_goal(seed):
    """Both styles, normal and counterfactual, all templates, under three simulator settings."""
    n = 0
    for _, variants in _instances(seed, range(len(TEMPLATES))):
        for inst in variants:
            problem = parse_problem(inst["bddl"])
            for plan in (inst["gold_1"], inst["gold_2"]):
                for cfg in CONFIGS:
                    result = simulate(problem, plan, grounder=Grounder(problem), config=cfg)
                    assert result.fully_executable, (inst["gold_1"], result.first_failure)
                    assert result.goal_satisfied, result.unsatisfied
                    n += 1
    assert n == len(TEMPLATES) * 2 * 2 * len(CONFIGS)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), pair=st.integers(0, 10_000))
def test_any_seed_and_pair_gives_checked_plans(seed, pair):
    for _, variants in _instances(seed, range(pair, pair + 1)):
        for inst in variants:
            assert check_plan(parse_problem(inst["bddl"]), inst["gold_1"], sim_config()) is None
            assert check_plan(parse_problem(inst["bddl"]), inst["gold_2"], sim_config()) is None


@pytest.mark.parametrize("seed", range(3))
def test_counterfactual_changes_what_a_correct_plan_is(seed):
    """The normal variant's gold plan fails on the counterfactual problem: the twist matters."""
    for template, (normal, counterfactual) in _instances(seed, range(len(TEMPLATES))):
        assert normal["bddl"] != counterfactual["bddl"]
        # only the scene shows the twist: same task text, same goal, another :init
        assert normal["task"] == counterfactual["task"]
        assert normal["bddl"].split("(:goal")[1] == counterfactual["bddl"].split("(:goal")[1]
        assert counterfactual["twist"] and counterfactual["twist_text"] and not normal["twist"]
        problem = parse_problem(counterfactual["bddl"])
        result = simulate(problem, normal["gold_1"], grounder=Grounder(problem), config=sim_config())
        assert not (result.fully_executable and result.goal_satisfied), template.activity


def test_generation_is_deterministic_and_prefix_stable(tmp_path):
    def files(root: Path) -> dict[str, bytes]:
        return {p.relative_to(root).as_posix(): p.read_bytes()
                for p in sorted(root.rglob("*")) if p.is_file()}

    generate(tmp_path / "a", 8, seed=5, progress=False, evaluation=sim_config())
    generate(tmp_path / "b", 8, seed=5, progress=False, evaluation=sim_config())
    generate(tmp_path / "c", 8, seed=6, progress=False, evaluation=sim_config())
    generate(tmp_path / "d", 4, seed=5, progress=False, evaluation=sim_config())
    a, b, c, d = (files(tmp_path / x) for x in "abcd")
    assert a == b
    assert a != c
    shared = [k for k in d if k.startswith("annotation/")]
    assert shared and all(a[k] == d[k] for k in shared)  # instance k does not depend on n
    assert sum(k.endswith(".png") for k in a) == 8
    # regenerating into an existing folder replaces it, leaving nothing else behind
    generate(tmp_path / "a", 2, seed=5, progress=False, evaluation=sim_config())
    assert sum(k.endswith(".bddl") for k in files(tmp_path / "a")) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "c", "d"]


def test_generated_root_reads_through_the_adapter(tmp_path):
    manifest = generate(tmp_path / "demo", 40, seed=1, progress=False, evaluation=sim_config())  # 20 pairs: every template
    rows, notes = load_dataset("demo", tmp_path / "demo", DEMO_PREPARE, progress=False)
    assert notes == [] and len(rows) == 40 == manifest["n"]
    assert manifest["version"] == 2 and len(manifest["twists"]) == 20
    for row in rows:
        assert row["bddl_ok"] and row["problems"] == [] and row["warnings"] == []
        assert row["gold_1"] and row["gold_2"] and row["task"] and len(row["frames"]) == 1
        assert row["split_source"] == "activities.txt"
    assert {r["variant"] for r in rows} == {"normal", "counterfactual"}
    by_activity: dict[str, set[str]] = {}
    for row in rows:
        by_activity.setdefault(row["activity"], set()).add(row["split"])
    assert all(len(s) == 1 for s in by_activity.values())  # an activity lives in one split
    assert {next(iter(s)) for s in by_activity.values()} == {"train", "val", "test"}


@pytest.mark.parametrize("seed", range(5))
def test_splits_are_by_template_60_20_20(seed):
    splits = template_splits(seed)
    assert set(splits) == {t.activity for t in TEMPLATES}
    counts = {s: sum(v == s for v in splits.values()) for s in ("train", "val", "test")}
    assert counts == {"train": 12, "val": 4, "test": 4}
    plan = instance_plan(40, seed)
    assert [v for _, _, v in plan[:4]] == [0, 1, 0, 1]
    assert len({t.activity for _, t, _ in plan}) == len(TEMPLATES)


def test_cli_demo_data_and_errors(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["demo-data", "--n", "3", "--seed", "2", "--out", str(out), "--no-frames"]) == 0
    assert "wrote 3 instances" in capsys.readouterr().out
    info = json.loads((out / "manifest.json").read_text())
    assert info["n"] == 3 and info["frames"] is False
    assert not list(out.rglob("*.png"))
    assert main(["demo-data", "--n", "0", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--n must be at least 1" in err
    assert not (tmp_path / "e").exists()
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("x")
    assert main(["demo-data", "--n", "2", "--out", str(precious)]) == 2
    assert "not a dataset written by gala demo-data" in capsys.readouterr().err
    assert (precious / "thesis.tex").read_text() == "x"


def test_demo_adapter_explains_a_missing_dataset(tmp_path):
    with pytest.raises(DatasetError, match="gala demo-data"):
        load_dataset("demo", tmp_path, DEMO_PREPARE)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="unreadable manifest"):
        load_dataset("demo", tmp_path, DEMO_PREPARE)


def test_no_actplan_text_in_generated_descriptions(actplan_root, tmp_path):
    """The generator writes its own words: no sentence of an ActPlan-1K task text reappears."""
    theirs = set()
    for path in list(actplan_root.rglob("task_description_*.txt")):
        for sentence in path.read_text(encoding="utf-8", errors="replace").replace("\n", " ").split("."):
            if len(sentence.split()) >= 5:
                theirs.add(" ".join(sentence.lower().split()))
    assert theirs
    generate(tmp_path / "demo", 20, seed=0, progress=False, evaluation=sim_config())
    ours = set()
    for path in (tmp_path / "demo").rglob("task_description_*.txt"):
        for sentence in path.read_text(encoding="utf-8").replace("\n", " ").split("."):
            ours.add(" ".join(sentence.lower().split()))
    assert not ours & theirs


def test_second_gold_style_differs_beyond_naming():
    """Style 2 is another annotator: synonyms always, and for most instances another walking
    granularity or another order of independent steps, still reaching the goal."""
    from gala_core.data.plans import parse_step

    def canon(plan):
        out = []
        for text in plan:
            st = parse_step(text)
            args = [a.replace("_", "") for a in st.args]
            if st.verb in ("place_inside", "place_on_top"):
                args = sorted(args)
            out.append((st.verb, tuple(args)))
        return out

    differs, n = 0, 0
    for _, variants in _instances(0, range(len(TEMPLATES) * 2)):
        for inst in variants:
            n += 1
            assert inst["gold_2"] != inst["gold_1"]
            assert any(s.split("(")[0] in STYLE_2_VERBS.values() for s in inst["gold_2"])
            differs += canon(inst["gold_1"]) != canon(inst["gold_2"])
    assert n == 4 * len(TEMPLATES) and differs >= 0.7 * n, differs


def test_style_2_spellings_are_ones_the_evaluator_knows():
    """The second style's other spellings are train spellings of the verb table, so a correct
    style-2 plan is read as the same actions (an unknown spelling would fail its first step)."""
    from gala_core.data.plans import VERB_TABLE

    assert STYLE_2_VERBS
    for verb, spelling in STYLE_2_VERBS.items():
        assert spelling in VERB_TABLE[verb], (verb, spelling)


def test_corr_is_the_goal_check_on_generated_households(tmp_path):
    """Corr = Goal for every generated instance, right or wrong plan; Table 1 drops empty rows."""
    from gala_core.evaluation.metrics import aggregate, score_samples

    generate(tmp_path / "demo", 8, seed=2, progress=False, evaluation=sim_config())
    rows, _ = load_dataset("demo", tmp_path / "demo", DEMO_PREPARE, progress=False)
    assert {r["dataset"] for r in rows} == {"demo"}
    by_pair: dict[str, dict] = {}
    for r in rows:
        by_pair.setdefault(r["sample_id"].split("/")[1], {})[r["variant"]] = r
    # the normal gold plan on the counterfactual problem: fails the goal by construction
    plans = {r["sample_id"]: list(r["gold_1"]) for r in rows}
    for pair in by_pair.values():
        if "counterfactual" in pair and "normal" in pair:
            plans[pair["counterfactual"]["sample_id"]] = list(pair["normal"]["gold_1"])
    cfg = evaluate_cfg(judge="learned")
    scored = score_samples(rows, plans, {r["sample_id"]: r["gold_1"] for r in rows}, cfg,
                           progress=False)
    assert [r["corr"] for r in scored] == [r["goal"] for r in scored]
    assert {r["goal"] for r in scored if r["variant"] == "counterfactual"} == {0.0}
    assert {r["goal"] for r in scored if r["variant"] == "normal"} == {1.0}
    assert aggregate([])["all"]["n"] == 0  # nothing scored: Table 1 leaves such a source out
