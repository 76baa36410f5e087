"""Gold-plan and human-agreement report for the symbolic simulator, for parameter sweeps.

Scores the shipped gold plans (both styles) and the human-labelled GPT-4V / Gemini plans with
the evaluate stage's own code, under ``params.yaml``'s ``evaluate`` section with overrides:

    python measure/gold_report.py [--root DATA] [--set proximity=room] [--set hand_capacity=2]
        [--failures] [--json] [--goal-out results/gold_goal.json]

Prints gold Exec (mean step share, share of fully executable plans), Goal (strict) and Corr
(the judge) per style, the agreement of Corr, Goal and the "LCS >= t" judge with the human
labels (t fit on train), and the failing gold plans grouped by cause (``--failures`` lists each one).

``--goal-out FILE [--splits train val]`` instead measures the goal check itself, under each
``evaluate.simulator.reading`` (strict, faithful, intended): the share of gold plans (both
styles) that reach their BDDL goal per split; the train failures grouped by the kind of goal
literal left unsatisfied and by issue 24's categories (``gold_failures``); and the leniency
checks (another activity's gold plan reaching the goal; cut-in-half, no-placing,
repeated-first-half and last-third-dropped gold plans rejected where the whole one passes).
Written with provenance.stamp() and the evaluate params hash. The reading is chosen on train;
val is measured once, never tuned on.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.evaluation import metrics as ev  # noqa: E402
from gala_core.evaluation import reports as rep  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import stamp, write_results  # noqa: E402


def _value(text: str):
    return yaml.safe_load(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override evaluate.simulator.KEY (or evaluate.KEY for "
                         "grounding_threshold / lcs_threshold)")
    ap.add_argument("--failures", action="store_true", help="list every failing gold plan")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--goal-out", default=None, metavar="FILE",
                    help="measure gold goal reach per reading and split; write FILE")
    ap.add_argument("--splits", nargs="+", default=["train", "val"],
                    help="splits --goal-out measures (the reading is chosen on train alone)")
    a = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    cfg["simulator"] = dict(cfg.get("simulator") or {})
    for item in a.set:
        key, _, value = item.partition("=")
        target = cfg if key in ("grounding_threshold", "lcs_threshold") else cfg["simulator"]
        target[key] = _value(value)
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    if a.goal_out:
        return goal_report(samples, cfg, Path(a.goal_out), a.splits)
    rows, metrics, _ = ev.run_sources(samples, ["gold", "gold_2", "gpt4v", "gemini"], cfg,
                                      progress=False)
    report = rep.agreement(samples, rows, fit_split=cfg.get("agreement_fit_split", "train"))
    failures_md, causes = rep.gold_failure_report(samples, rows)
    gold = {}
    for src in ("gold", "gold_2"):
        scored = [r for r in rows[src] if r["excluded"] is None]
        gold[src] = {"n": len(scored), "exec": metrics[src]["all"]["exec"],
                     "fully_executable": sum(r["exec"] == 1.0 for r in scored) / len(scored),
                     "corr": metrics[src]["all"]["corr"], "goal": metrics[src]["all"]["goal"]}
    if a.json:
        print(json.dumps({"config": cfg, "gold": gold, "agreement": report, "causes": causes},
                         indent=1))
        return 0
    print(f"evaluate config: {json.dumps(cfg, sort_keys=True)}")
    for src, g in gold.items():
        print(f"{src:7s} n={g['n']}  Exec={g['exec']:.3f}  fully executable="
              f"{g['fully_executable']:.3f}  Goal={g['goal']:.3f}  Corr (judge)={g['corr']:.3f}")
    print()
    print(rep.agreement_markdown(report))
    for src, c in causes.items():
        print(f"{src}: {c['failing']}/{c['plans']} failing: {c['causes']}")
    if a.failures:
        print()
        print(failures_md)
    return 0


def _literal_kind(conjunct: str) -> str:
    """``(forall (?x - cat) (inside ?x bin.n.01_1))`` -> ``forall inside``: the cause class."""
    words = re.findall(r"\((not |forall|exists|forpairs|fornpairs|forn|or|and|imply)?\s*\(?([a-z_]+)",
                       conjunct)
    head = conjunct[1:].split(" ", 1)[0]
    preds = [p for _, p in words if p not in ("not", "forall", "exists", "forpairs", "fornpairs",
                                               "forn", "or", "and", "imply")]
    negated = conjunct.startswith("(not ")
    pred = preds[0] if preds else head
    return (f"{head} " if head in ("forall", "exists", "forpairs", "fornpairs", "forn", "or",
                                     "imply") else "") + ("not " if negated else "") + pred


#: The issue's categories of goal literals gold plans leave false (issue 24, part 1), by
#: :func:`_literal_kind`: a placement of one named instance, nextto / touching, stains and
#: dust left, a state change (sliced, soaked, frozen, cooked), a quantified placement.
CATEGORIES = {
    "placement_of_named_instance": lambda k: k in ("inside", "ontop", "onfloor", "under"),
    "nextto": lambda k: k.split()[-1] in ("nextto", "touching"),
    "not_stained_or_dusty": lambda k: k.split()[-1] in ("stained", "dusty"),
    "sliced_soaked_frozen_cooked": lambda k: k.split()[-1] in ("sliced", "soaked", "frozen",
                                                               "cooked"),
    "quantified_placement": lambda k: k.split()[0] in ("forall", "exists", "forpairs",
                                                       "fornpairs", "forn", "or")
    and k.split()[-1] in ("inside", "ontop", "onfloor", "under"),
}
READINGS = ("strict", "faithful", "intended")
MUTATIONS = ("cut_short", "no_placing", "repeat_first_half", "drop_last_third")
PLACEMENT = ("inside", "ontop", "onfloor", "under", "nextto", "touching")


def category_of(kind: str) -> str:
    return next((name for name, test in CATEGORIES.items() if test(kind)), "other")


def _goal_rows(samples: list[dict], plans: dict, cfg: dict) -> dict[str, dict]:
    """sample_id -> EVAL_SAMPLES row of ``plans`` (the goal check alone: no judge, no LCS)."""
    rows = ev.score_samples([s for s in samples if s["sample_id"] in plans], plans, {},
                            {**cfg, "judge": "goal"}, progress=False, desc="goal")
    return {r["sample_id"]: r for r in rows if r["excluded"] is None}


def _needs_placing(sample: dict) -> bool:
    """The goal wants something put somewhere that is not there at ``:init``."""
    from gala_core.data.bddl import parse_problem
    from gala_core.evaluation.goals import goal_literals
    from gala_core.evaluation.simulator import WorldState

    problem = parse_problem(sample["bddl"], source=sample["sample_id"])
    init = WorldState.from_problem(problem)
    return any(want and atom.predicate in PLACEMENT and not init.holds(atom)
               for atom, want in goal_literals(problem.goal, problem.objects))


def leniency(samples: list[dict], cfg: dict, whole: dict[str, dict[str, dict]]) -> dict:
    """What must keep failing: another activity's gold plan (goal reached), and each mutation
    of a gold plan that reaches its goal (share rejected; no_placing also where the goal needs
    a placement). ``whole``: style -> sample_id -> row of the whole gold plan."""
    from gala_core.evaluation.negatives import make_negatives

    by_id = {s["sample_id"]: s for s in samples}
    out: dict = {}
    other_hits = other_n = 0
    per_kind: dict[str, list[bool]] = {k: [] for k in MUTATIONS}
    placing_kind: list[bool] = []
    for col in ("gold_1", "gold_2"):
        negs = make_negatives(samples, col, seed=0, kinds=("other_activity", *MUTATIONS))
        for kind in ("other_activity", *MUTATIONS):
            chosen = {n["sample_id"]: n["plan"] for n in negs if n["kind"] == kind
                      and (kind == "other_activity" or whole[col].get(n["sample_id"], {})
                           .get("goal") == 1.0)}
            rows = _goal_rows(samples, chosen, cfg)
            if kind == "other_activity":
                other_hits += sum(r["goal"] == 1.0 for r in rows.values())
                other_n += len(rows)
                continue
            per_kind[kind] += [r["goal"] == 0.0 for r in rows.values()]
            if kind == "no_placing":
                placing_kind += [r["goal"] == 0.0 for sid, r in rows.items()
                                 if _needs_placing(by_id[sid])]
    out["other_activity_goal_reached"] = {"n": other_n, "rate": _rate(other_hits, other_n)}
    for kind, rejected in per_kind.items():
        out[f"{kind}_rejected"] = {"n": len(rejected), "rate": _rate(sum(rejected), len(rejected))}
    out["no_placing_rejected_where_goal_needs_placing"] = {
        "n": len(placing_kind), "rate": _rate(sum(placing_kind), len(placing_kind))}
    return out


def _rate(part: int, whole: int) -> float | None:
    return round(part / whole, 4) if whole else None


def _reading_block(samples: list[dict], cfg: dict, reading: str, splits: list[str]) -> dict:
    """Gold goal reach per style and split, train failures by kind and category, leniency."""
    from collections import Counter

    run_cfg = {**cfg, "simulator": {**cfg["simulator"], "reading": reading}}
    block: dict = {"goal": {}, "leniency": {}}
    kinds: Counter = Counter()
    failing: Counter = Counter()
    for split in splits:
        subset = [s for s in samples if s["split"] == split]
        whole = {col: _goal_rows(subset, {s["sample_id"]: s[col] for s in subset if s[col]},
                                 run_cfg) for col in ("gold_1", "gold_2")}
        for col, rows in whole.items():
            block["goal"].setdefault(col, {})[split] = {
                "n": len(rows), "goal_reached": _rate(sum(r["goal"] for r in rows.values()),
                                                      len(rows))}
            if split == "train":
                for r in rows.values():
                    failing[col] += not r["goal"]
                    kinds.update(_literal_kind(c) for c in r["unsatisfied"])
        block["leniency"][split] = leniency(subset, run_cfg, whole)
    categories: Counter = Counter()
    for kind, n in kinds.items():
        categories[category_of(kind)] += n
    block["gold_failures"] = {"train_failing_plans": dict(failing),
                              "unsatisfied_literals_by_kind": dict(kinds.most_common()),
                              "unsatisfied_by_category": dict(categories.most_common())}
    print(reading, json.dumps(block["goal"]), json.dumps(block["leniency"]))
    return block


def goal_report(samples: list[dict], cfg: dict, out: Path, splits: list[str]) -> int:
    """Gold goal reach per reading and split, train failures by kind and category, and the
    leniency checks, per reading (issue 24, part 1)."""
    import hashlib

    params_hash = hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]
    report: dict = {**stamp(), "evaluate_params_sha256_16": params_hash, "splits": splits,
                    "readings": {}, "targets": {
                        "goal_reached_train": ">= 0.85 for each gold style",
                        "goal_reached_val": ">= 0.75 (measured once)",
                        "other_activity_goal_reached": "<= 0.03",
                        "each_mutation_rejected": ">= 0.85 where the whole gold plan passes"}}
    for reading in READINGS:
        report["readings"][reading] = _reading_block(samples, cfg, reading, splits)
    write_results(out, report)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
