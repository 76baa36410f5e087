"""evaluate: per-sample scoring, aggregation, Table 1, agreement, predictions files, bad input."""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gala_core.cli import main
from gala_core.errors import ConfigError, GalaError
from gala_core.evaluation import metrics as ev
from gala_core.evaluation import reports
from gala_core.evaluation.judge import ALL_FEATURES
from tests.support.conf import evaluate_cfg

ANNOTATED = "Beechwood_0_int/assembling_gift_baskets/0/sample_0"


@pytest.fixture(scope="session")
def embedder():
    from gala_core.embeddings import shared_embedder

    return shared_embedder()


@pytest.fixture(scope="module")
def samples(actplan_root):
    from gala_core.benchmarks.actplan1k.dataset import load_instances

    rows, _ = load_instances(actplan_root, progress=False)
    return rows


def _row(variant, exec_, lcs, corr, split="train", excluded=None, goal=None):
    return {"sample_id": f"{variant}{exec_}{lcs}{corr}", "split": split, "variant": variant,
            "exec": exec_, "lcs": lcs, "corr": corr, "excluded": excluded,
            "goal": corr if goal is None else goal}


def test_aggregate_means_per_variant_and_split():
    rows = [_row("normal", 1.0, 0.5, 1.0, goal=0.0), _row("normal", 0.5, 0.5, 0.0, split="val"),
            _row("counterfactual", 0.0, 0.2, 0.0),
            # malformed BDDL: no Exec / Corr / Goal, but an LCS (it needs no BDDL)
            _row("counterfactual", None, 0.8, None, excluded="malformed BDDL")]
    m = ev.aggregate(rows)
    assert m["all"] == {"exec": 0.5, "lcs": 0.5, "corr": pytest.approx(1 / 3, abs=1e-6),
                        "goal": 0.0, "n": 3, "n_lcs": 4}
    assert m["normal"] == {"exec": 0.75, "lcs": 0.5, "corr": 0.5, "goal": 0.0, "n": 2,
                           "n_lcs": 2}
    assert m["counterfactual"]["n"] == 1 and m["excluded"] == 1
    assert m["counterfactual"]["lcs"] == 0.5 and m["counterfactual"]["n_lcs"] == 2
    assert m["splits"]["val"]["all"]["n"] == 1 and m["splits"]["train"]["all"]["n"] == 2
    assert "splits" not in ev.aggregate(rows[:1])


def test_confusion_and_mcc():
    c = reports.confusion([True, True, False, False], [True, False, False, False])
    assert c["confusion"] == {"tp": 1, "fp": 1, "fn": 0, "tn": 2}
    assert c["accuracy"] == 0.75 and c["judged_rate"] == 0.5
    assert c["mcc"] == pytest.approx(1 / 3 ** 0.5, abs=1e-6)
    assert reports.confusion([True, False], [True, False])["mcc"] == 1.0
    assert reports.confusion([True, True], [True, False])["mcc"] == 0.0  # undefined -> 0


def test_lcs_threshold_is_fit_on_train_only():
    samples = [{"sample_id": f"s{i}", "gpt4v_correct": lab, "gemini_correct": None}
               for i, lab in enumerate([True, False, True, False])]

    def row(i, split, corr, lcs, goal):
        return {"sample_id": f"s{i}", "split": split, "excluded": None, "corr": corr,
                "lcs": lcs, "goal": goal, "goal_progress": goal, "judge_score": corr,
                "exec": 1.0}

    scored = {"gpt4v": [
        row(0, "train", 1.0, 0.9, 1.0), row(1, "train", 0.0, 0.3, 1.0),
        # on val, the labels would want a different t: it must not leak into the fit
        row(2, "val", 1.0, 0.1, 1.0), row(3, "val", 0.0, 0.05, 1.0),
    ]}
    rep = reports.agreement(samples, scored)
    assert rep["lcs_threshold_t"] == 0.9
    assert rep["split_train"]["lcs_threshold"]["mcc"] == 1.0
    assert rep["split_val"]["lcs_threshold"]["confusion"] == {"tp": 0, "fp": 0, "fn": 1, "tn": 1}
    assert rep["split_val"]["goal"]["confusion"] == {"tp": 1, "fp": 1, "fn": 0, "tn": 0}
    assert rep["split_val"]["corr"]["confusion"] == {"tp": 1, "fp": 0, "fn": 0, "tn": 1}
    assert rep["split_val"]["corr"]["auroc"] == 1.0 and rep["split_val"]["human_rate"] == 0.5
    assert rep["split_val"]["goal"]["auroc"] == 0.5  # a constant score ranks nothing
    assert rep["gemini"]["corr"]["n"] == 0
    assert "| pooled | 4 | Corr (judge) |" in reports.agreement_markdown(rep)


def test_read_predictions_jsonl_and_parquet(tmp_path):
    jl = tmp_path / "p.jsonl"
    jl.write_text("\n".join([
        json.dumps({"sample_id": "a", "plan": "walk_to(x) grab(y)"}),
        "{not json",
        json.dumps({"sample_id": "b", "plan": ["walk_to(x)", "  ", "grab(y)"]}),
        json.dumps({"sample_id": "c", "plan": 3}),
        json.dumps({"plan": "grab(y)"}),
        json.dumps({"sample_id": "a", "plan": "grab(z)"}),
    ]) + "\n")
    plans, notes = ev.read_predictions(jl)
    assert plans == {"a": ["walk_to(x)", "grab(y)"], "b": ["walk_to(x)", "grab(y)"]}
    assert [n.split(": ", 1)[0] for n in notes] == [f"{jl}:{i}" for i in (2, 4, 5, 6)]
    pq.write_table(pa.table({"sample_id": ["a"], "plan": [["grab(y)"]]}), tmp_path / "p.parquet")
    assert ev.read_predictions(tmp_path / "p.parquet")[0] == {"a": ["grab(y)"]}
    pq.write_table(pa.table({"id": ["a"]}), tmp_path / "q.parquet")
    with pytest.raises(GalaError, match="'sample_id' and 'plan'"):
        ev.read_predictions(tmp_path / "q.parquet")
    with pytest.raises(GalaError, match="not found"):
        ev.read_predictions(tmp_path / "none.jsonl")
    with pytest.raises(ConfigError, match="neither one of"):
        ev.plans_for([], "gpt5")


def test_unknown_simulator_key_is_a_config_error():
    with pytest.raises(ConfigError, match="hands"):
        ev.simulator_config(evaluate_cfg(simulator={"hands": 3}))


def test_bad_plans_score_with_a_reason(samples, embedder):
    from gala_core.data.plans import CUT_MARK, MAX_PLAN_STEPS

    sample = next(s for s in samples if s["sample_id"] == ANNOTATED)
    malformed = next(s for s in samples if not s["bddl_ok"])
    long_plan = ["walk_to(table)", "grab(cookie)", "place_inside(basket_1, cookie)"] * 3334
    plans = {ANNOTATED: []}
    cases = {
        "empty": [],
        "garbage": ["asdf qwer", "grab(", "))("],
        "unknown": ["teleport(cookie)", "grab(unicorn)"],
        "long": long_plan,
    }
    for name, plan in cases.items():
        plans = {ANNOTATED: plan, malformed["sample_id"]: ["walk_to(kitchen)"]}
        refs = {ANNOTATED: sample["gold_1"], malformed["sample_id"]: malformed["gold_1"]}
        rows = ev.score_samples([sample, malformed], plans, refs, evaluate_cfg(), embedder=embedder,
                                progress=False)
        row, bad = rows
        assert bad["excluded"] and "malformed BDDL" in bad["excluded"]
        # LCS needs no BDDL; Exec / Goal / Corr do
        assert bad["lcs"] is not None and 0.0 <= bad["lcs"] <= 1.0
        assert bad["exec"] is None and bad["corr"] is None and bad["goal"] is None
        assert row["excluded"] is None, name
        assert 0.0 <= row["exec"] <= 1.0 and row["corr"] in (0.0, 1.0)
        assert row["goal"] in (0.0, 1.0) and 0.0 < row["judge_score"] < 1.0
        assert set(ev.features_of(row)) == set(ALL_FEATURES)
        if name == "empty":
            assert row["exec"] == 0.0 and row["lcs"] == 0.0 and row["corr"] == 0.0
            assert row["first_failure_reason"] == "empty plan"
        elif name in ("garbage", "unknown"):
            assert row["exec"] < 1.0 and row["first_failure_step"] == 0
            assert row["first_failure_reason"]
            trace = json.loads(row["trace"])
            assert len(trace) == row["n_steps"] and all("reason" in t for t in trace
                                                        if not t["ok"])
        else:
            # bounded: the first MAX_PLAN_STEPS steps and one failing step recording the cut
            assert row["n_steps"] == MAX_PLAN_STEPS + 1 < len(long_plan)
            last = json.loads(row["trace"])[-1]
            assert last["raw"].startswith(CUT_MARK) and not last["ok"], last
    assert "teleport" in ev.score_samples([sample], {ANNOTATED: cases["unknown"]},
                                          {ANNOTATED: []}, evaluate_cfg(), embedder=embedder,
                                          progress=False)[0]["unknown_verbs"]


def test_shipped_sources_on_real_data(samples, embedder):
    subset = [s for s in samples if s["activity"] in
              sorted({s["activity"] for s in samples})[:6]]
    rows, metrics, _ = ev.evaluate_source(subset, "gpt4v", evaluate_cfg(), embedder=embedder, progress=False)
    assert len(rows) == len(subset)
    assert set(metrics) >= {"all", "normal", "counterfactual", "excluded"}
    assert metrics["all"]["n"] + metrics["excluded"] == len(subset)
    gold_rows, gold_metrics, _ = ev.evaluate_source(subset, "gold", evaluate_cfg(), embedder=embedder,
                                                    progress=False)
    assert gold_metrics["all"]["lcs"] == 1.0  # a plan against itself
    assert all(json.loads(r["trace"]) for r in gold_rows if r["excluded"] is None)
    scored = [r for r in gold_rows if r["excluded"] is None]
    # a plan against itself reaches what its reference reaches
    assert all(ev.features_of(r)["achieved_recall"] == 1.0 for r in scored)
    assert gold_metrics["all"]["corr"] >= gold_metrics["all"]["goal"]
    cross, cross_metrics, _ = ev.evaluate_source(subset, "gold_2_vs_1", evaluate_cfg(), embedder=embedder,
                                                 progress=False)
    assert [r["sample_id"] for r in cross] == [s["sample_id"] for s in subset]
    assert cross_metrics["all"]["lcs"] < 1.0  # the other style's reference: not itself


def test_cli_evaluate_writes_metrics_samples_and_table(actplan_root, tmp_path, capsys):
    pred = tmp_path / "pred.jsonl"
    pred.write_text(json.dumps({"sample_id": ANNOTATED, "plan": "walk_to(table) grab(cookie)"})
                    + "\n")
    out = tmp_path / "out"
    assert main(["evaluate", "--dataset", str(actplan_root), "--plans", str(pred), "--out",
                 str(out), "--params", str(tmp_path / "none.yaml")]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["all"]["n"] == 1 and metrics["normal"]["n"] == 1
    assert metrics["counterfactual"]["n"] == 0
    assert set(metrics["splits"]) == {"train", "val"}
    assert (out / "samples.parquet").exists() and "| pred |" in (out / "table1.md").read_text()
    assert main(["evaluate", "--dataset", str(tmp_path / "none"), "--plans", "gold", "--out",
                 str(out)]) == 2
    assert "dataset root does not exist" in capsys.readouterr().err


def test_classify_gold_failures():
    task = "The goal is to achieve the following: Ensure that the cookie is in the basket."
    trace = json.dumps([{"args": [{"instance": "cookie.n.01_1"}, {"instance": "basket.n.01_1"}]}])
    base = {"first_failure_reason": None, "first_failure_step": None, "trace": trace}
    assert reports.classify_failure({**base, "first_failure_reason": "unknown object 'x': none",
                                "first_failure_step": 3}, task)[0] == \
        "annotation: step names nothing in the scene"
    cause, detail = reports.classify_failure({**base, "first_failure_step": 1, "first_failure_reason":
                                         "basket.n.01_1 is not within reach of the agent (at "
                                         "table.n.02_1)"}, task)
    assert cause == "simulator gap: reach (the plan acts where it did not walk to)"
    assert "step 1" in detail
    ignored = {**base, "unsatisfied": ["(inside candle.n.01_1 basket.n.01_1)"]}
    assert reports.classify_failure({**ignored, "trace": json.dumps([])}, task)[0] == \
        "annotation: plan ignores goal"
    assert reports.classify_failure(ignored, task)[0] == "annotation: goal not in task description"
    effect = {**base, "unsatisfied": ["(inside cookie.n.01_1 basket.n.01_1)"]}
    assert reports.classify_failure(effect, task)[0] == "simulator gap: effect"
    assert reports.classify_failure({**base, "unsatisfied": []}, task)[0] == "ok"


def test_classify_untouched_goal_instances():
    from gala_core.data.bddl import parse_problem

    problem = parse_problem("""(define (problem p) (:domain igibson)
      (:objects plate.n.04_1 plate.n.04_2 - plate.n.04 carton.n.02_1 - carton.n.02)
      (:init (ontop plate.n.04_1 carton.n.02_1))
      (:goal (forall (?plate.n.04 - plate.n.04) (inside ?plate.n.04 ?carton.n.02_1))))""")
    row = {"first_failure_reason": None, "first_failure_step": None,
           "unsatisfied": ["(forall (?plate.n.04 - plate.n.04) (inside ?plate.n.04 carton.n.02_1))"],
           "trace": json.dumps([{"args": [{"instance": "plate.n.04_1"},
                                          {"instance": "carton.n.02_1"}]}])}
    cause, detail = reports.classify_failure(row, "goal is to put plates in the carton", problem)
    assert cause == "annotation: plan leaves goal objects untouched"
    assert detail.endswith("never referred to: plate.n.04_2")


def test_headline_carries_the_step1_area_accuracies_of_val(tmp_path):
    from gala_core.data.io import write_json
    from gala_core.pipeline.evaluate import _headline_extra

    path = tmp_path / "area_label.json"
    write_json({"val": {"accuracy": 0.65, "object_accuracy": 0.74, "n": 299}}, path)
    extra = _headline_extra(None, {"area_label": path})
    assert extra == {"area_accuracy_val": 0.65, "area_object_accuracy_val": 0.74}
    write_json({"val": {"accuracy": 0.5}}, path)  # a metrics file from before the object level
    assert _headline_extra(None, {"area_label": path}) == {"area_accuracy_val": 0.5}


def test_headline_judge_agreement_is_vals_not_pooled_with_the_fit_split():
    from gala_core.pipeline.evaluate import _headline_extra

    def block(mcc, n):
        return {"n": n, "corr": {"mcc": mcc, "auroc": mcc + 0.2}}

    report = {"pooled": block(0.57, 628), "split_train": block(0.55, 466),
              "split_val": block(0.61, 162)}
    assert _headline_extra(report, {}) == {"judge_val": {"mcc": 0.61, "auroc": 0.81, "n": 162}}
    # no labelled val plans: no judge figure at all (never the train or pooled one)
    assert _headline_extra({"pooled": block(0.57, 466), "split_train": block(0.57, 466)},
                           {}) == {}
