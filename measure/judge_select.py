"""The Corr judge chosen on ActPlan-1K train, out of fold (issue 30): which feature set.

Reads the **train split only** (val is never loaded here). Scores, with the evaluate stage's own
code, train's labelled GPT-4V / Gemini plans, the two gold styles against each other and the
synthetic negatives of every kind (:mod:`gala_core.evaluation.negatives`) under each
``--reading``; then, per candidate judge, runs the fit-judge stage's own cross-validated fit
(:func:`gala_core.evaluation.judge_fit.fit_judge`: ``evaluate.judge_fit``'s grid and
constraints, folds grouped by activity) and recomputes the chosen configuration's out-of-fold
verdicts to report:

- MCC with the human labels (``sklearn.metrics.matthews_corrcoef``) and a 95 % interval from an
  activity-clustered bootstrap of the out-of-fold verdicts;
- the rate gap: max over plan sources of |judged correct rate - human rate|;
- the second gold style judged correct with the first as reference (``gold_2_vs_1``), all and
  where it executes (Exec >= 0.95), and the reverse;
- each mutation rejected (judged incorrect): all of them, and where the whole gold plan is
  judged correct. Only ``evaluate.judge_fit.negatives.kinds`` are fitted on; the other kinds
  (first half twice, last third dropped, opening steps removed) are measured only.

Candidates: today's feature sets (``evaluate.judge_fit.feature_sets``) and the same plus the
reference-relative features (``reference``, ``reference_semantic``), under each ``--reading``
and each ``--closed-default`` (``evaluate.simulator.closed_default``: whether an openable
thing the BDDL does not say is open starts closed) and each ``--proximity``
(``evaluate.simulator.proximity``: how near the agent must be to what it acts on). Beside each
variant: the gold plans' (both styles, cross-style rows) goal reach and Exec under it. The choice, stated before the run: the
highest out-of-fold MCC among the candidates whose fit meets its constraints (as
``fit_judge`` does) and that reject each of the issue's mutations at least 85 % of the time
(:data:`MUTATIONS`, out of fold); failing that, among those meeting the fit's constraints;
failing that, the highest MCC.
Note: within a candidate the grid point is chosen on the same out-of-fold MCC, so each figure
is slightly optimistic (no nested CV); the comparison between candidates is like for like.

Every row is scored as the evaluate and fit-judge stages score it: a labelled plan against its
gold style with the other style beside it as a second reference (``metrics.source_references``;
a cross-style gold pair and a negative made from a gold style have no other reference, never
themselves). ``--one-reference`` withholds the second style (the behaviour before it was
passed), for the comparison.

    python measure/judge_select.py --readings strict --closed-defaults openable explicit \
        --json results/judge_select.json
    python measure/judge_select.py --readings strict --proximities spot room any \
        --json results/judge_select_proximity.json
    python measure/judge_select.py --readings strict --one-reference \
        --json results/judge_select_one_ref.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.evaluation import judge_fit as jf  # noqa: E402
from gala_core.evaluation.judge_fit import oof_verdicts  # noqa: E402
from gala_core.evaluation.negatives import KINDS  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import write_results  # noqa: E402

CANDIDATES = {"today": None,  # evaluate.judge_fit.feature_sets
              "reference": ("reference", "reference_semantic"),
              "failures": ("failures", "failures_semantic")}
#: The issue's mutations (names of gala_core.evaluation.negatives.KINDS).
MUTATIONS = ("cut_short", "repeat_first_half", "drop_last_third", "no_placing", "no_opening")
#: The share of each mutation the choice asks to be rejected (issue 30's target).
MUTATION_REJECTED = 0.85
TARGETS = {"oof_mcc": ">= 0.65", "val_mcc": ">= 0.60", "max_rate_gap": "<= 0.05",
           "second_style_judged_correct": ">= 0.85",
           "each_mutation_rejected": f">= {MUTATION_REJECTED}"}
N_BOOT = 2000


def score_rows(train: list[dict], cfg: dict, reading: str, cache: Path | None) -> dict:
    """Labelled, gold-pair and negative rows of train under ``reading`` (cached as JSON)."""
    from gala_core.pipeline.fit_judge import negative_rows, training_rows

    if cache is not None and cache.is_file():
        return json.loads(cache.read_text())
    cfg = {**cfg, "simulator": {**cfg["simulator"], "reading": reading}}
    t0, c0 = time.perf_counter(), time.process_time()
    labelled, gold = training_rows(train, cfg, "train", progress=False)
    negatives = negative_rows(train, cfg, "train", kinds=list(KINDS),
                              seed=int(cfg["judge_fit"]["negatives"]["seed"]), progress=False)
    out = {"labelled": labelled, "gold": gold, "negatives": negatives,
           "seconds": round(time.perf_counter() - t0, 1),
           "cpu_seconds": round(time.process_time() - c0, 1)}
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_text(json.dumps(out))
    return out


def gold_plan_figures(gold: list[dict]) -> dict:
    """Goal reach and Exec of the gold plans scored as cross-style rows (each style against the
    other), pooled over both styles."""
    if not gold:
        return {"n": 0}
    return {"n": len(gold),
            "goal_reached": round(float(np.mean([float(r["goal"]) >= 1.0 for r in gold])), 4),
            "mean_exec": round(float(np.mean([float(r["exec"]) for r in gold])), 4),
            "every_step_executes": int(sum(float(r["exec"]) >= 1.0 for r in gold))}


def _mcc(y, pred) -> float:
    from sklearn.metrics import matthews_corrcoef

    return float(matthews_corrcoef(y, pred))


def clustered_interval(y: np.ndarray, pred: np.ndarray, groups: list[str], seed: int = 0
                       ) -> list[float]:
    """95 % percentile interval of MCC, resampling whole activities (the unit of the folds)."""
    rng = np.random.default_rng(seed)
    acts = sorted(set(groups))
    idx = {a: np.array([i for i, g in enumerate(groups) if g == a]) for a in acts}
    vals = []
    for _ in range(N_BOOT):
        pick = np.concatenate([idx[a] for a in rng.choice(acts, size=len(acts))])
        if 0 < y[pick].sum() < len(pick) and 0 < pred[pick].sum() < len(pick):
            vals.append(_mcc(y[pick], pred[pick]))
    return [round(float(np.percentile(vals, 2.5)), 4), round(float(np.percentile(vals, 97.5)), 4)]


def figures(rows: dict, v: dict) -> dict:
    """Agreement, rate gap, gold acceptance and mutation rejection of one candidate."""
    from sklearn.metrics import roc_auc_score

    lab, gold, negs = rows["labelled"], rows["gold"], rows["negatives"]
    y = np.array([bool(r["label"]) for r in lab])
    src = np.array([r["source"] for r in lab])
    out = {"oof_mcc": round(_mcc(y, v["lab"]), 4),
           "oof_mcc_interval95": clustered_interval(y, v["lab"], [r["activity"] for r in lab]),
           "oof_auroc": round(float(roc_auc_score(y, v["lab_prob"])), 4),
           "rates": {s: {"human": round(float(y[src == s].mean()), 4),
                         "judged": round(float(v["lab"][src == s].mean()), 4)}
                     for s in sorted(set(src))}}
    out["max_rate_gap"] = round(max(abs(b["human"] - b["judged"]) for b in out["rates"].values()),
                                4)
    gsrc = np.array([r["source"] for r in gold])
    gexec = np.array([float(r["exec"]) >= 0.95 for r in gold])
    out["gold_judged_correct"] = {
        s: {"all": round(float(v["gold"][gsrc == s].mean()), 4),
            "exec_ok": round(float(v["gold"][(gsrc == s) & gexec].mean()), 4),
            "n": int((gsrc == s).sum())} for s in sorted(set(gsrc))}
    accepted = {(r["source"], r["sample_id"]) for r, ok in zip(gold, v["gold"]) if ok}
    kinds = sorted({r["kind"] for r in negs})
    rej = {}
    for k in kinds:
        idx = [i for i, r in enumerate(negs) if r["kind"] == k]
        acc = [i for i in idx if (negs[i]["source"], negs[i]["sample_id"]) in accepted]
        rej[k] = {"n": len(idx), "rejected": round(float(np.mean(~v["neg"][idx])), 4),
                  "n_whole_accepted": len(acc),
                  "rejected_where_whole_accepted": (round(float(np.mean(~v["neg"][acc])), 4)
                                                    if acc else None)}
    out["mutation_rejection"] = rej
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--readings", nargs="+", default=["strict"])
    ap.add_argument("--closed-defaults", nargs="+", default=None,
                    choices=("openable", "explicit"),
                    help="evaluate.simulator.closed_default values to compare (default: "
                         "params' one)")
    ap.add_argument("--proximities", nargs="+", default=None, choices=("spot", "room", "any"),
                    help="evaluate.simulator.proximity values to compare (default: params' one)")
    ap.add_argument("--cache", default=None, help="folder for the scored rows (JSON per reading)")
    ap.add_argument("--activities", type=int, default=0,
                    help="smoke run: only the first N train activities (sorted)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--one-reference", action="store_true",
                    help="score against one gold style only (no second reference): the "
                         "judge's inputs before the other style was passed, for comparison")
    a = ap.parse_args(argv)
    if a.one_reference:
        from gala_core.evaluation import metrics as ev

        ev.source_references = lambda samples, source, reference="gold_1": {}
        ev.other_references = lambda samples, ref_col, plan_col=None: {}
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    fit_cfg = cfg["judge_fit"]
    neg_cfg = fit_cfg["negatives"]
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    train = [s for s in samples if s["split"] == "train"]  # val is never read here
    del samples
    if a.activities:
        keep = sorted({s["activity"] for s in train})[: a.activities]
        train = [s for s in train if s["activity"] in keep]
    report: dict = {"targets": TARGETS, "one_reference": a.one_reference, "readings": {},
                    "candidates": {
        k: list(v or fit_cfg["feature_sets"]) for k, v in CANDIDATES.items()},
        "measured_apart": {"pair_classifier": "measure/judge_pair.py, results/judge_pair.json"}}
    best = None
    closed_defaults = a.closed_defaults or [cfg["simulator"]["closed_default"]]
    proximities = a.proximities or [cfg["simulator"]["proximity"]]
    for reading, closed, near in [(r, c, p) for r in a.readings for c in closed_defaults
                                  for p in proximities]:
        # one key per simulator variant; the params' values keep the plain name
        key = "/".join([reading] + [v for v, d in ((closed, "closed_default"),
                                                   (near, "proximity"))
                                    if v != cfg["simulator"][d]])
        run_cfg = {**cfg, "simulator": {**cfg["simulator"], "closed_default": closed,
                                        "proximity": near}}
        cache = Path(a.cache) / f"judge_select_{key.replace('/', '_')}.json" if a.cache else None
        rows = score_rows(train, run_cfg, reading, cache)
        fit_rows = [r for r in rows["negatives"] if r["kind"] in neg_cfg["kinds"]]
        block = {"scoring_seconds": rows["seconds"], "scoring_cpu_seconds": rows["cpu_seconds"],
                 "n_labelled": len(rows["labelled"]), "n_gold_pairs": len(rows["gold"]),
                 "n_negatives": len(rows["negatives"]), "candidates": {},
                 "gold_plans": gold_plan_figures(rows["gold"])}
        for name, sets in CANDIDATES.items():
            c0 = time.process_time()
            _, cv = jf.fit_judge(
                rows["labelled"], rows["gold"], C_grid=fit_cfg["C_grid"],
                gold_weights=fit_cfg["gold_weights"],
                feature_sets=list(sets or fit_cfg["feature_sets"]), n_folds=fit_cfg["folds"],
                min_gold_acceptance=fit_cfg["min_gold_acceptance"],
                max_rate_gap=fit_cfg["max_rate_gap"], negatives=fit_rows,
                negative_weights=neg_cfg["weights"],
                min_unfinished_rejection=neg_cfg["min_unfinished_rejection"])
            v = oof_verdicts(rows, cv, neg_cfg["kinds"], fit_cfg["folds"])
            fig = figures(rows, v)
            # the recomputed verdicts are the fit's own: the same MCC
            assert abs(fig["oof_mcc"] - cv["oof_mcc"]) < 1e-3, (fig["oof_mcc"], cv["oof_mcc"])
            block["candidates"][name] = {
                "chosen": {k: cv[k] for k in ("feature_set", "C", "gold_weight", "threshold",
                                              "negative_weight", "constraints_met")},
                **fig, "fit_cpu_seconds": round(time.process_time() - c0, 1)}
            print(key, name, json.dumps({k: fig[k] for k in ("oof_mcc",
                                                                 "oof_mcc_interval95",
                                                                 "max_rate_gap")}), flush=True)
            # a mutation with no rows is not met (an empty kind must not pass the rule)
            rejection = fig["mutation_rejection"]
            mutations_met = all(k in rejection and rejection[k]["rejected"] >= MUTATION_REJECTED
                                for k in MUTATIONS)
            block["candidates"][name]["mutations_met"] = mutations_met
            rank = (cv["constraints_met"] and mutations_met, cv["constraints_met"],
                    fig["oof_mcc"])
            if best is None or rank > best[0]:
                best = (rank, reading, closed, near, name)
        block["reading"], block["closed_default"], block["proximity"] = reading, closed, near
        report["readings"][key] = block
    report["chosen"] = {"reading": best[1], "closed_default": best[2], "proximity": best[3],
                        "candidate": best[4],
                        "constraints_met": best[0][1], "mutations_met": best[0][0],
                        "rule": "highest out-of-fold MCC among candidates meeting the fit's "
                                "constraints and rejecting each mutation >= 85 %, over the "
                                "readings, closed defaults and proximities measured (failing that: among "
                                "those meeting the fit's constraints; failing that: the "
                                "highest MCC)"}
    if a.json:
        write_results(a.json, report)
    print(json.dumps(report["chosen"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
