"""The Corr judge: goal literals and progress, the judge file, its rules, its fit on train
only, its agreement with the human labels and the gold-vs-gold check on the shipped plans."""

from __future__ import annotations

import json
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gala_core.config import load_params
from gala_core.data.bddl import Atom, parse_problem
from gala_core.errors import ConfigError
from gala_core.evaluation import metrics as ev
from gala_core.evaluation import reports
from gala_core.evaluation.goals import goal_holds, goal_progress
from gala_core.evaluation.judge import (
    ALL_FEATURES,
    DEFAULT_MODEL,
    FEATURES,
    Judge,
    goal_literals,
    load_judge,
    matches_reference,
    never_places,
    verdict,
)
from tests.support.conf import evaluate_cfg
from tests.support.paths import REPO_ROOT

TOY = """(define (problem toy) (:domain igibson)
  (:objects cup.n.01_1 cup.n.01_2 cup.n.01_3 - cup.n.01 box.n.01_1 box.n.01_2 - box.n.01
            table.n.02_1 - table.n.02 floor.n.01_1 - floor.n.01 agent.n.01_1 - agent.n.01)
  (:init (ontop cup.n.01_1 table.n.02_1) (ontop cup.n.01_2 table.n.02_1)
         (ontop cup.n.01_3 table.n.02_1) (onfloor box.n.01_1 floor.n.01_1)
         (onfloor box.n.01_2 floor.n.01_1) (dusty table.n.02_1) (inroom table.n.02_1 kitchen)
         (inroom floor.n.01_1 kitchen) (onfloor agent.n.01_1 floor.n.01_1))
  (:goal (and %s)))"""

GOALS = [
    "(forall (?cup.n.01 - cup.n.01) (inside ?cup.n.01 box.n.01_1))",
    "(exists (?box.n.01 - box.n.01) (inside cup.n.01_1 ?box.n.01))",
    "(forn (2) (?cup.n.01 - cup.n.01) (inside ?cup.n.01 box.n.01_2))",
    "(forpairs (?cup.n.01 - cup.n.01) (?box.n.01 - box.n.01) (inside ?cup.n.01 ?box.n.01))",
    "(fornpairs (2) (?cup.n.01 - cup.n.01) (?box.n.01 - box.n.01) (inside ?cup.n.01 ?box.n.01))",
    "(not (dusty table.n.02_1))",
    "(or (ontop cup.n.01_2 box.n.01_1) (inside cup.n.01_2 box.n.01_2))",
    "(imply (inside cup.n.01_3 box.n.01_1) (not (dusty table.n.02_1)))",
]
PAIRS = [(c, b) for c in ("cup.n.01_1", "cup.n.01_2", "cup.n.01_3")
         for b in ("box.n.01_1", "box.n.01_2")]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(GOALS), min_size=1, max_size=3, unique=True),
       st.sets(st.sampled_from(PAIRS)), st.booleans(), st.booleans())
def test_goal_progress_in_unit_interval_and_one_exactly_when_goal_holds(goals, inside, dusty,
                                                                         ontop):
    problem = parse_problem(TOY % " ".join(goals))
    facts = {("inside", c, b) for c, b in inside} | ({("dusty", "table.n.02_1")} if dusty
                                                     else set())
    if ontop:
        facts.add(("ontop", "cup.n.01_2", "box.n.01_1"))

    def holds(atom: Atom) -> bool:
        return (atom.predicate, *atom.args) in facts

    progress = goal_progress(problem.goal, problem.objects, holds)
    assert 0.0 <= progress <= 1.0
    assert (progress == 1.0) == goal_holds(problem.goal, problem.objects, holds)


def test_goal_literals_expand_quantifiers_and_polarity():
    problem = parse_problem(TOY % " ".join(GOALS[0:1] + GOALS[5:6] + GOALS[7:8]))
    lits = goal_literals(problem.goal, problem.objects)
    assert (Atom("inside", ("cup.n.01_2", "box.n.01_1")), True) in lits
    assert (Atom("dusty", ("table.n.02_1",)), False) in lits  # under not
    # imply: the antecedent's literal is wanted false, the consequent's as written
    assert (Atom("inside", ("cup.n.01_3", "box.n.01_1")), False) in lits
    assert len(lits) == len(set(lits)) == 5
    assert len(goal_literals(problem.goal, problem.objects, limit=2)) == 2


# ----------------------------------------------------------------------- judge file and rules


def _features(**kw) -> dict[str, float]:
    base = {k: 0.5 for k in ALL_FEATURES}
    base.update(exec=1.0, ref_achieved_none=0.0, ref_places=1.0, placement_recall=1.0)
    base.update(kw)
    return base


def test_judge_file_round_trip_and_bad_files(tmp_path):
    judge = load_judge()
    assert DEFAULT_MODEL.is_file() and set(judge.features) <= set(ALL_FEATURES)
    again = Judge.from_json(json.loads(json.dumps(judge.to_json())))
    assert again == judge
    x = _features()
    assert 0.0 < judge.probability(x) < 1.0
    with pytest.raises(ConfigError, match="judge file not found"):
        load_judge(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="unreadable judge file"):
        load_judge(bad)
    bad.write_text(json.dumps({**judge.to_json(), "features": ["telepathy"], "mean": [0],
                               "scale": [1], "coef": [1]}))
    with pytest.raises(ConfigError, match="unknown features"):
        load_judge(bad)
    bad.write_text(json.dumps({"features": []}))
    with pytest.raises(ConfigError, match="not a judge file"):
        load_judge(bad)


def test_verdict_rules_veto_and_reference_match():
    always = Judge(("exec",), (0.0,), (1.0,), (0.0,), 50.0, 0.5, {})   # p ~ 1
    never = Judge(("exec",), (0.0,), (1.0,), (0.0,), -50.0, 0.5, {})   # p ~ 0
    # a plan that places none of the goal objects the reference placed: wrong, whatever p
    unplaced = _features(placement_recall=0.0)
    assert never_places(unplaced) and verdict("learned", unplaced, always)[0] == 0.0
    # a plan that reaches everything its reference reached and executes: right, whatever p
    match = _features(achieved_recall=1.0, rel_progress=1.0)
    assert matches_reference(match) and verdict("learned", match, never)[0] == 1.0
    assert not matches_reference(_features(achieved_recall=1.0, rel_progress=1.0, exec=0.5))
    # a reference that achieved nothing proves nothing
    assert not matches_reference(_features(achieved_recall=1.0, rel_progress=1.0,
                                           ref_achieved_none=1.0))
    corr, score = verdict("learned", _features(), always)
    assert corr == 1.0 and score == pytest.approx(1.0)
    assert verdict("goal", _features(goal=1.0), None) == (1.0, None)
    assert verdict("relative_goal", match, None)[0] == 1.0
    assert verdict("relative_goal", unplaced, None)[0] == 0.0
    with pytest.raises(ConfigError, match="evaluate.judge must be one of"):
        verdict("oracle", _features(), None)
    with pytest.raises(ConfigError, match="evaluate.judge must be one of"):
        ev.judge_kind({"judge": "oracle"})


# ----------------------------------------------------------------- fit and agreement (shipped)


@pytest.fixture(scope="module")
def samples(actplan_root):
    from gala_core.benchmarks.actplan1k.dataset import load_instances

    rows, _ = load_instances(actplan_root, progress=False)
    return rows


@pytest.fixture(scope="module")
def params():
    return load_params(REPO_ROOT / "params.yaml")


@pytest.fixture(scope="module")
def scored(samples, params):
    """Every labelled shipped plan and both cross-style gold sets, scored with the committed
    judge (the one expensive step of this file, shared by the tests below)."""
    sources = ["gpt4v", "gemini", *ev.CROSS_GOLD]
    rows, _, _ = ev.run_sources(samples, sources, params["evaluate"], progress=False)
    return rows


def test_training_rows_read_only_the_fit_split(samples, params):
    from gala_core.pipeline.fit_judge import training_rows

    # two activities of each split: rows come from the train ones only
    acts = {sp: sorted({s["activity"] for s in samples if s["split"] == sp})[:2]
            for sp in ("train", "val")}
    subset = [s for s in samples if s["activity"] in acts["train"] + acts["val"]]
    labelled, gold = training_rows(subset, params["evaluate"], "train", progress=False)
    train_ids = {s["sample_id"] for s in subset if s["split"] == "train"}
    assert labelled and gold
    assert {r["sample_id"] for r in labelled + gold} <= train_ids
    assert all(set(FEATURES) <= set(r) for r in labelled + gold)
    with pytest.raises(ConfigError, match="no instances in the 'test' split"):
        training_rows(subset, params["evaluate"], "test", progress=False)


@pytest.mark.slow  # scores every labelled shipped plan on real data (minutes)
def test_agreement_on_the_shipped_plans(samples, scored):
    report = reports.agreement(samples, scored, fit_split="train")
    t = report["lcs_threshold_t"]
    assert 0.0 <= t <= 1.0
    train = [(r["lcs"], label) for _, r, label in reports.labelled_rows(samples, scored)
             if r["split"] == "train"]
    assert t == reports.best_lcs_threshold([x for x, _ in train], [y for _, y in train])
    for key in ("pooled", "split_val", "gpt4v", "gemini", "split_val/gpt4v"):
        block = report[key]
        assert block["n"] > 50
        for judge in ("corr", "goal", "lcs_threshold"):
            assert block[judge]["mcc"] > 0.0, (key, judge)
            assert block[judge]["auroc"] is not None and block[judge]["auroc"] > 0.5
    val = report["split_val"]
    assert val["corr"]["mcc"] > val["goal"]["mcc"]  # the judge agrees better than the strict check
    c = report["pooled"]["corr"]["confusion"]
    assert sum(c.values()) == report["pooled"]["n"]
    gold = report["gold_vs_gold"]["gold_2_vs_1"]["all"]
    assert gold["n_exec_ok"] > 100 and 0.0 <= gold["judged_correct_exec_ok"] <= 1.0
    text = reports.agreement_markdown(report)
    assert "| split_val | " in text and "Corr (judge)" in text and "Gold vs gold" in text


def test_auroc_matches_the_pairwise_definition():
    scores, gold = [0.1, 0.4, 0.4, 0.8, 0.3], [False, True, False, True, False]
    pairs = [(p, n) for p, g in zip(scores, gold) if g for n, h in zip(scores, gold) if not h]
    expected = sum(1.0 if p > n else 0.5 if p == n else 0.0 for p, n in pairs) / len(pairs)
    assert reports.auroc(scores, gold) == pytest.approx(expected)
    assert reports.auroc([0.2, 0.3], [True, True]) is None


def test_removing_placing_steps_is_judged_wrong(samples, params):
    """A plan that never puts the goal objects where the goal wants them is wrong."""
    from gala_core.data.plans import parse_step

    cfg = params["evaluate"]
    chosen, plans, refs = [], {}, {}
    for s in samples:
        if not s["bddl_ok"] or not s["gold_1"] or s["split"] != "val":
            continue
        kept = [step for step in s["gold_1"] if not parse_step(step).verb.startswith("place")]
        if len(kept) < len(s["gold_1"]):
            chosen.append(s)
            plans[s["sample_id"]], refs[s["sample_id"]] = kept, s["gold_1"]
    rows = ev.score_samples(chosen, plans, refs, cfg, progress=False)
    placing = [r for r in rows if ev.features_of(r)["ref_places"] == 1.0]
    assert len(placing) >= 20
    assert [r["sample_id"] for r in placing if r["corr"] == 1.0] == []


def test_a_100000_character_step_costs_little(samples):
    from gala_core.embeddings import shared_embedder

    embedder = shared_embedder()
    sample = next(s for s in samples if s["bddl_ok"] and s["gold_1"])
    sid = sample["sample_id"]
    ev.score_samples([sample], {sid: sample["gold_1"]}, {sid: sample["gold_1"]}, evaluate_cfg(),
                     embedder=embedder, progress=False)  # warm the caches
    for step in ("grab(" + "a_" * 50000 + ")", "place_inside(" + "b," * 50000 + ")",
                 "walk_to(" + "x" * 99991 + ")"):
        plan = ["walk_to(table)", step]
        # CPU time of this process: the bound holds on a loaded machine too
        t0 = time.process_time()
        row = ev.score_samples([sample], {sid: plan}, {sid: sample["gold_1"]}, evaluate_cfg(),
                               embedder=embedder, progress=False)[0]
        assert time.process_time() - t0 < 2.0, step[:20]
        trace = json.loads(row["trace"])
        assert "max_step_chars" in trace[1]["reason"] and len(trace[1]["raw"]) < 600
        assert row["exec"] == 0.5 and row["corr"] == 0.0


def test_gala_evaluate_on_a_root_with_only_unseen_activities(actplan_root, tmp_path,
                                                            monkeypatch, capsys):
    """No train split, no params.yaml, no DVC cache: the shipped judge file still scores."""
    import shutil

    from gala_core.cli import main

    lines = (actplan_root / "bleu-cls/data/finetuning_data.jsonl").read_text().splitlines()
    splits = dict(line.split("\t") for line in
                  (actplan_root / "bleu-cls/data/activities.txt").read_text().splitlines()
                  if line.strip())
    unseen = sorted(a for a, sp in splits.items() if sp.strip() == "val")[:3]
    root = tmp_path / "unseen"
    (root / "bleu-cls/data").mkdir(parents=True)
    (root / "bleu-cls/data/finetuning_data.jsonl").write_text(
        "\n".join(ln for ln in lines if json.loads(ln)["activity"] in unseen) + "\n")
    (root / "bleu-cls/data/activities.txt").write_text("".join(f"{a}\ttest\n" for a in unseen))
    for a in unseen:
        shutil.copytree(actplan_root / "bddl/activity_definitions" / a,
                        root / "bddl/activity_definitions" / a)
    monkeypatch.chdir(tmp_path)  # no params.yaml here: built-in defaults, packaged judge
    out = tmp_path / "out"
    assert main(["evaluate", "--dataset", str(root), "--plans", "gold_2_vs_1", "--out",
                 str(out), "--agreement"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["all"]["n"] > 0 and metrics["all"]["corr"] is not None
    assert "splits" not in metrics  # one split only: test
    agreement = json.loads((out / "agreement.json").read_text())
    assert agreement["split_test"]["corr"]["n"] > 0
    assert "Corr" in (out / "table1.md").read_text()
    assert "agreement with human labels" in capsys.readouterr().out


def test_fit_judge_refuses_a_split_other_than_train(params, tmp_path):
    """val is measured, never fitted on: fitting there needs an explicit override."""
    from gala_core.errors import ConfigError, GalaError
    from gala_core.pipeline.fit_judge import fit_judge_stage

    bad = {**params, "evaluate": {**params["evaluate"], "judge_fit": {
        **params["evaluate"]["judge_fit"], "split": "val"}}}
    missing = tmp_path / "samples.parquet"
    with pytest.raises(ConfigError, match="fitted on train only.*allow_non_train_split"):
        fit_judge_stage(bad, missing, tmp_path / "judge.json", progress=False)
    # the override passes this check (and stops at the next one: no samples artifact here)
    bad["evaluate"]["judge_fit"]["allow_non_train_split"] = True
    with pytest.raises(GalaError, match="samples.parquet"):
        fit_judge_stage(bad, missing, tmp_path / "judge.json", progress=False)
    assert not (tmp_path / "judge.json").exists()
    assert not (tmp_path / "judge.json").exists()


def test_failure_features_count_each_kind_beyond_the_references():
    from types import SimpleNamespace

    from gala_core.evaluation.judge import FAILURE_FEATURES, failure_features

    def run(*checks):
        return SimpleNamespace(trace=[{"ok": c is None, **({"check": c} if c else {})}
                                      for c in checks])

    plan = run(None, "obj_reachable", "obj_held", "target_open")
    alone = failure_features(plan, [None])
    assert set(alone) == set(FAILURE_FEATURES)
    assert alone["reach_failures"] == alone["reach_failures_excess"] == 0.25
    assert alone["held_failures"] == alone["closed_failures"] == 0.25
    assert alone["affordance_failures"] == 0.0
    # a failure the reference shares is the simulator's: only the share beyond it counts,
    # against the reference that fails least
    refs = [run("obj_reachable", None, None, None), run("tool_reachable", "obj_reachable")]
    got = failure_features(plan, refs)
    assert got["reach_failures"] == 0.25 and got["reach_failures_excess"] == 0.0
    assert got["held_failures_excess"] == 0.25
    assert failure_features(run(None, None), refs)["reach_failures_excess"] == 0.0
