"""Scoring plans: Executability, LCS and Correctness per sample, split normal / counterfactual.

- **Exec** = executable steps / steps, from the symbolic simulator (:mod:`gala_core.simulator`)
  run on the instance's BDDL ``:init``; an empty plan scores 0.
- **Corr** = 1 when the BDDL ``:goal`` holds in the simulator's final state, else 0.
- **LCS** = ActPlan-1K's definition (:mod:`gala_core.lcs`) against the reference gold plan.

Convention (ActPlan-1K): GPT-4V plans are scored against ``gold_1`` (jsonl ``gold_gpt`` /
``plan_gold_1.txt``), Gemini plans against ``gold_2`` (``gold_gemini`` / ``plan_gold_2.txt``);
a predictions file against ``evaluate.reference``.

Instances with malformed BDDL, or without a plan from the chosen source, are listed with the
reason (``excluded``) and left out of the means.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Iterable, Iterator
from dataclasses import fields
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core import schema
from gala_core.bddl import parse_problem
from gala_core.errors import BddlError, ConfigError, GalaError
from gala_core.io import read_table, write_json, write_table, write_text
from gala_core.plans import split_steps

# source name -> (samples column holding the plan, samples column of the reference gold plan)
SHIPPED_SOURCES = {
    "gold": ("gold_1", "gold_1"),
    "gold_2": ("gold_2", "gold_2"),
    "gpt4v": ("gpt4v_plan", "gold_1"),
    "gemini": ("gemini_plan", "gold_2"),
}
LABELS = {"gpt4v": "gpt4v_correct", "gemini": "gemini_correct"}
SOURCE_TITLES = {"gold": "Gold plan (style 1)", "gold_2": "Gold plan (style 2)",
                 "gpt4v": "GPT-4V (shipped)", "gemini": "Gemini-Pro-1.5 (shipped)"}
VARIANTS = ("normal", "counterfactual")


# ------------------------------------------------------------------------------------ config


def simulator_config(cfg: dict[str, Any]):
    """``evaluate.simulator`` (+ ``evaluate.grounding_threshold``) -> SimConfig, checked."""
    from gala_core.simulator import SimConfig

    known = {f.name for f in fields(SimConfig)}
    sim = dict(cfg.get("simulator") or {})
    unknown = sorted(set(sim) - known)
    if unknown:
        raise ConfigError(f"unknown evaluate.simulator keys {unknown}; known: {sorted(known)}",
                          path="params.yaml")
    if "grounding_threshold" in cfg:
        sim["grounding_threshold"] = float(cfg["grounding_threshold"])
    return SimConfig(**sim)


# ------------------------------------------------------------------------------------- plans


def read_predictions(path: str | Path) -> tuple[dict[str, list[str]], list[str]]:
    """``sample_id -> steps`` from Parquet or JSONL (``plan``: a list of steps or plan text).

    Returns (plans, notes): a line that cannot be read is noted and skipped.
    """
    path = Path(path)
    if not path.exists():
        raise GalaError("predictions file not found", path=path)
    plans: dict[str, list[str]] = {}
    notes: list[str] = []

    def add(where: str, sample_id: Any, plan: Any) -> None:
        if not isinstance(sample_id, str) or not sample_id:
            notes.append(f"{where}: no 'sample_id'; skipped")
        elif sample_id in plans:
            notes.append(f"{where}: second plan for {sample_id!r}; kept the first")
        elif isinstance(plan, str):
            plans[sample_id] = split_steps(plan)
        elif isinstance(plan, (list, tuple)) and all(isinstance(s, str) for s in plan):
            plans[sample_id] = [" ".join(s.split()) for s in plan if s.strip()]
        else:
            notes.append(f"{where}: 'plan' must be a string or a list of strings; skipped")

    if path.suffix == ".parquet":
        table = read_table(path)
        if not {"sample_id", "plan"} <= set(table.column_names):
            raise GalaError("predictions need columns 'sample_id' and 'plan'", path=path)
        for i, row in enumerate(table.select(["sample_id", "plan"]).to_pylist()):
            add(f"{path}:row {i}", row["sample_id"], row["plan"])
    elif path.suffix in (".jsonl", ".json"):
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                notes.append(f"{path}:{lineno}: not valid JSON ({exc.msg}); skipped")
                continue
            if not isinstance(row, dict):
                notes.append(f"{path}:{lineno}: not a JSON object; skipped")
                continue
            add(f"{path}:{lineno}", row.get("sample_id"), row.get("plan"))
    else:
        raise GalaError("predictions must be .parquet or .jsonl", path=path)
    return plans, notes


def plans_for(samples: list[dict], source: str, reference: str = "gold_1"
              ) -> tuple[dict[str, list[str]], dict[str, list[str]], list[str]]:
    """(plans, references, notes) for a shipped source name or a predictions file path."""
    if source in SHIPPED_SOURCES:
        plan_col, ref_col = SHIPPED_SOURCES[source]
        plans = {s["sample_id"]: s[plan_col] for s in samples if s[plan_col]}
        notes: list[str] = []
    else:
        if reference not in ("gold_1", "gold_2"):
            raise ConfigError(f"evaluate.reference must be gold_1 or gold_2, got {reference!r}",
                              path="params.yaml")
        if not (source.endswith(".parquet") or source.endswith(".jsonl")):
            raise ConfigError(f"plan source {source!r} is neither one of "
                              f"{', '.join(SHIPPED_SOURCES)} nor a .parquet/.jsonl file")
        plans, notes = read_predictions(source)
        ref_col = reference
        known = {s["sample_id"] for s in samples}
        unknown = sorted(set(plans) - known)
        if unknown:
            notes.append(f"{len(unknown)} predictions for unknown sample_ids ignored, e.g. "
                         f"{unknown[0]!r}")
    refs = {s["sample_id"]: s[ref_col] for s in samples}
    return plans, refs, notes


# ----------------------------------------------------------------------------------- scoring


def score_samples(samples: list[dict], plans: dict[str, list[str]],
                  references: dict[str, list[str]], cfg: dict[str, Any], *, embedder=None,
                  progress: bool = True, desc: str = "evaluate") -> list[dict]:
    """One EVAL_SAMPLES row per sample (excluded ones with their reason)."""
    from gala_core.grounding import Grounder
    from gala_core.lcs import lcs_scores
    from gala_core.simulator import simulate

    sim_cfg = simulator_config(cfg)
    lcs_threshold = float(cfg.get("lcs_threshold", 0.8))
    if embedder is None:
        from gala_core.embeddings import shared_embedder

        embedder = shared_embedder()
    rows: list[dict] = []
    lcs_jobs: list[tuple[int, list[str], list[str]]] = []
    for s in tqdm(samples, desc=desc, unit="sample", disable=not progress):
        sid = s["sample_id"]
        row = {"sample_id": sid, "split": s["split"], "scene": s["scene"],
               "activity": s["activity"], "variant": s["variant"], "n_steps": 0, "exec": None,
               "lcs": None, "corr": None, "first_failure_step": None,
               "first_failure_reason": None, "unknown_verbs": [], "unsatisfied": [],
               "goal_progress": None, "trace": "[]", "excluded": None}
        plan = plans.get(sid)
        if not s["bddl_ok"]:
            row["excluded"] = "; ".join(s["problems"]) or "malformed BDDL"
        elif plan is None:
            row["excluded"] = "no plan for this sample"
        else:
            try:
                problem = parse_problem(s["bddl"], source=s["bddl_path"] or sid)
            except BddlError as exc:
                row["excluded"] = f"malformed BDDL: {exc}"
            else:
                row.update(_simulate_row(problem, plan, sim_cfg, embedder, Grounder, simulate))
                ref = references.get(sid) or []
                if ref:
                    lcs_jobs.append((len(rows), plan, ref))
        rows.append(row)
    if lcs_jobs:
        scores = lcs_scores([(p, r) for _, p, r in lcs_jobs], embedder, threshold=lcs_threshold)
        for (i, _, _), value in zip(lcs_jobs, scores):
            rows[i]["lcs"] = float(value)
    return rows


def _simulate_row(problem, plan, sim_cfg, embedder, Grounder, simulate) -> dict:
    from gala_core.goals import goal_progress

    grounder = Grounder(problem, embedder=embedder, threshold=sim_cfg.grounding_threshold)
    result = simulate(problem, plan, grounder=grounder, config=sim_cfg)
    progress = goal_progress(problem.goal, problem.objects, result.final_state.holds)
    if not plan:
        return {"n_steps": 0, "exec": 0.0, "corr": float(result.goal_satisfied),
                "first_failure_step": None, "first_failure_reason": "empty plan",
                "unknown_verbs": [], "unsatisfied": result.unsatisfied,
                "goal_progress": progress, "trace": "[]"}
    unknown = sorted({t["verb"] for t in result.trace if not t.get("known", True) and t["verb"]})
    first = result.first_failure
    return {
        "n_steps": len(result.executable),
        "exec": sum(result.executable) / len(result.executable),
        "corr": float(result.goal_satisfied),
        "first_failure_step": first[0] if first else None,
        "first_failure_reason": first[1] if first else None,
        "unknown_verbs": unknown,
        "unsatisfied": result.unsatisfied,
        "goal_progress": round(progress, 6),
        "trace": json.dumps(result.trace, sort_keys=True, default=str),
    }


# ------------------------------------------------------------------------------- aggregation


def _mean(values: Iterable[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return round(sum(vals) / len(vals), 6) if vals else None


def _cell(rows: list[dict]) -> dict:
    scored = [r for r in rows if r["excluded"] is None]
    return {"exec": _mean(r["exec"] for r in scored), "lcs": _mean(r["lcs"] for r in scored),
            "corr": _mean(r["corr"] for r in scored), "n": len(scored)}


def aggregate(rows: list[dict]) -> dict:
    """``{"all"|"normal"|"counterfactual": {exec, lcs, corr, n}, "excluded": n,
    "splits": {split: {...}}}`` (``splits`` only when there are several)."""

    def block(subset: list[dict]) -> dict:
        out = {"all": _cell(subset)}
        for v in VARIANTS:
            out[v] = _cell([r for r in subset if r["variant"] == v])
        return out

    metrics = block(rows)
    metrics["excluded"] = sum(1 for r in rows if r["excluded"] is not None)
    splits = sorted({r["split"] for r in rows})
    if len(splits) > 1:
        metrics["splits"] = {sp: block([r for r in rows if r["split"] == sp]) for sp in splits}
    return metrics


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.1f}"


def table1(results: dict[str, dict], split: str | None = None) -> str:
    """Markdown table laid out as the paper's Table 1 (values in %)."""
    title = f" ({split} split)" if split else ""
    lines = [f"Plans scored on ActPlan-1K{title}. Exec, LCS and Corr in %; n = scored instances.",
             "",
             "| Method | Normal Exec | Normal LCS | Normal Corr | Counterfactual Exec | "
             "Counterfactual LCS | Counterfactual Corr | n |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for source, metrics in results.items():
        m = metrics["splits"][split] if split else metrics
        n, c = m["normal"], m["counterfactual"]
        name = SOURCE_TITLES.get(source, source)
        lines.append(f"| {name} | {_pct(n['exec'])} | {_pct(n['lcs'])} | {_pct(n['corr'])} | "
                     f"{_pct(c['exec'])} | {_pct(c['lcs'])} | {_pct(c['corr'])} | "
                     f"{m['all']['n']} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------- agreement with people


def confusion(pred: list[bool], gold: list[bool]) -> dict:
    tp = sum(p and g for p, g in zip(pred, gold))
    tn = sum((not p) and (not g) for p, g in zip(pred, gold))
    fp = sum(p and not g for p, g in zip(pred, gold))
    fn = sum((not p) and g for p, g in zip(pred, gold))
    denom = math.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    n = len(pred)
    return {"n": n, "accuracy": round((tp + tn) / n, 6) if n else None,
            "mcc": round((tp * tn - fp * fn) / denom, 6) if denom else 0.0,
            "confusion": {"tp": tp, "fp": fp, "fn": fn, "tn": tn}}


def best_lcs_threshold(lcs: list[float], gold: list[bool]) -> float:
    """The t maximising MCC of ``lcs >= t`` (ties: the smallest t), from these pairs only."""
    best_t, best = 0.0, -2.0
    for t in sorted(set(lcs)):
        m = confusion([v >= t for v in lcs], gold)["mcc"]
        if m > best + 1e-12:
            best_t, best = t, m
    return best_t


def labelled_rows(samples: list[dict], scored: dict[str, list[dict]]
                  ) -> Iterator[tuple[str, dict, bool]]:
    """(source, scored row, human label) for every scored shipped plan with a label and LCS."""
    label_of = {(src, s["sample_id"]): s[LABELS[src]] for src in LABELS for s in samples}
    for src in LABELS:
        for r in scored.get(src, []):
            label = label_of.get((src, r["sample_id"]))
            if r["excluded"] is None and label is not None and r["lcs"] is not None:
                yield src, r, bool(label)


def agreement(samples: list[dict], scored: dict[str, list[dict]], fit_split: str = "train"
              ) -> dict:
    """Corr vs the human labels of the shipped GPT-4V / Gemini plans, beside "LCS >= t".

    A third judge, "Corr and Exec = 1", also requires every step to execute (people reject
    plans that skip a needed step even when the goal state would still come out right).

    ``t`` is chosen on ``fit_split`` only (pooled over both models) and applied everywhere.
    """
    # (source, split, corr, lcs, label, fully executable)
    pairs = [(src, r["split"], bool(r["corr"]), float(r["lcs"]), label, r["exec"] == 1.0)
             for src, r, label in labelled_rows(samples, scored)]
    fit = [p for p in pairs if p[1] == fit_split]
    t = best_lcs_threshold([p[3] for p in fit], [p[4] for p in fit]) if fit else 0.8

    def judge(subset):
        gold = [p[4] for p in subset]
        return {"simulator_corr": confusion([p[2] for p in subset], gold),
                "corr_and_exec": confusion([p[2] and p[5] for p in subset], gold),
                "lcs_threshold": confusion([p[3] >= t for p in subset], gold),
                "human_correct_rate": round(sum(gold) / len(gold), 6) if gold else None}

    out: dict[str, Any] = {"lcs_threshold_t": t, "t_fit_on": fit_split, "pooled": judge(pairs)}
    for src in LABELS:
        out[src] = judge([p for p in pairs if p[0] == src])
    for sp in sorted({p[1] for p in pairs}):
        out[f"split_{sp}"] = judge([p for p in pairs if p[1] == sp])
    return out


def agreement_markdown(report: dict) -> str:
    lines = [f"Agreement with human correctness labels (LCS judge: LCS >= "
             f"{report['lcs_threshold_t']:.4f}, t fit on the {report['t_fit_on']} split).", "",
             "| plans | n | judge | accuracy | MCC | TP | FP | FN | TN |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|"]
    for key, value in report.items():
        if not isinstance(value, dict) or "simulator_corr" not in value:
            continue
        for judge_name, title in (("simulator_corr", "simulator Corr"),
                                  ("corr_and_exec", "Corr and Exec = 1"),
                                  ("lcs_threshold", "LCS >= t")):
            j = value[judge_name]
            c = j["confusion"]
            acc = "–" if j["accuracy"] is None else f"{j['accuracy']:.3f}"
            lines.append(f"| {key} | {j['n']} | {title} | {acc} | {j['mcc']:.3f} | "
                         f"{c['tp']} | {c['fp']} | {c['fn']} | {c['tn']} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ entry points


def evaluate_source(samples: list[dict], source: str, cfg: dict[str, Any], *, embedder=None,
                    progress: bool = True) -> tuple[list[dict], dict, list[str]]:
    plans, refs, notes = plans_for(samples, source, cfg.get("reference", "gold_1"))
    rows = score_samples(samples, plans, refs, cfg, embedder=embedder, progress=progress,
                         desc=f"evaluate[{Path(source).name}]")
    return rows, aggregate(rows), notes


def write_source_outputs(out_dir: str | Path, source: str, rows: list[dict], metrics: dict
                         ) -> None:
    out_dir = Path(out_dir)
    write_table(rows, out_dir / "samples.parquet", schema.EVAL_SAMPLES)
    write_json(metrics, out_dir / "metrics.json")
    write_text(table1_with_splits({source_key(source): metrics}), out_dir / "table1.md")


def table1_with_splits(results: dict[str, dict]) -> str:
    """Table 1 over all instances, then one per split (the splits of the first source)."""
    text = table1(results)
    for split in next(iter(results.values())).get("splits", {}):
        text += "\n" + table1(results, split)
    return text


def write_agreement(out_dir: str | Path, samples: list[dict], scored: dict[str, list[dict]],
                    fit_split: str = "train") -> dict:
    """agreement.json and agreement.md under ``out_dir``; returns the report."""
    report = agreement(samples, scored, fit_split=fit_split)
    write_json(report, Path(out_dir) / "agreement.json")
    write_text(agreement_markdown(report), Path(out_dir) / "agreement.md")
    return report


def agreement_summary(report: dict) -> str:
    """One line: MCC of each judge on the pooled labelled plans."""
    pooled = report["pooled"]
    return (f"agreement with human labels: simulator Corr MCC "
            f"{pooled['simulator_corr']['mcc']:.3f} (n={pooled['simulator_corr']['n']}), "
            f"Corr and Exec=1 MCC {pooled['corr_and_exec']['mcc']:.3f}, LCS>=t MCC "
            f"{pooled['lcs_threshold']['mcc']:.3f}")


def source_key(source: str) -> str:
    """Short name of a plan source for file names and metrics keys."""
    return source if source in SHIPPED_SOURCES else Path(source).stem


def agreement_pairs_csv(samples: list[dict], scored: dict[str, list[dict]], t: float) -> str:
    """One row per labelled shipped plan: human label beside both judges (for dvc plots)."""
    def yes(b: bool) -> str:
        return "correct" if b else "wrong"

    out = ["source,sample_id,split,human,simulator,lcs_judge"]
    for src, r, label in labelled_rows(samples, scored):
        out.append(f"{src},{r['sample_id']},{r['split']},{yes(label)},"
                   f"{yes(bool(r['corr']))},{yes(r['lcs'] >= t)}")
    return "\n".join(out) + "\n"


def summary_line(source: str, metrics: dict, seconds: float) -> str:
    a, n, c = metrics["all"], metrics["normal"], metrics["counterfactual"]
    return (f"{source}: {a['n']} scored, {metrics['excluded']} excluded; "
            f"exec {_pct(a['exec'])} lcs {_pct(a['lcs'])} corr {_pct(a['corr'])} "
            f"(normal corr {_pct(n['corr'])}, counterfactual corr {_pct(c['corr'])}); "
            f"{seconds:.1f}s")


def run_sources(samples: list[dict], sources: list[str], cfg: dict[str, Any], *,
                progress: bool = True) -> tuple[dict[str, list[dict]], dict[str, dict], list[str]]:
    from gala_core.embeddings import shared_embedder

    embedder = shared_embedder()
    all_rows, all_metrics, lines = {}, {}, []
    for source in sources:
        t0 = time.perf_counter()
        rows, metrics, notes = evaluate_source(samples, source, cfg, embedder=embedder,
                                               progress=progress)
        all_rows[source], all_metrics[source] = rows, metrics
        lines.extend(notes)
        lines.append(summary_line(source, metrics, time.perf_counter() - t0))
    return all_rows, all_metrics, lines


# ------------------------------------------------------------------- gold-plan failure report

_GOAL_SENTENCE_RE = re.compile(r"goal is to (?:achieve the following:)?(.*?)(?:generate admissible|$)",
                               re.S | re.I)
_NAMES_NOTHING = ("unknown object", "unknown target", "unknown verb", "not an action",
                  "no object")


def _conjunct_lemmas(conjunct: str) -> set[str]:
    return {w for lemma in re.findall(r"([A-Za-z_]+)\.n\.\d+", conjunct)
            for w in lemma.lower().split("_")}


def classify_failure(row: dict, task: str, problem=None) -> tuple[str, str]:
    """(cause, detail) of a gold plan that is not fully executable or misses its goal.

    Causes: ``annotation: step names nothing in the scene`` (unknown object/verb),
    ``simulator gap: <rule>`` (a rule rejected a step: a modelling gap, or a sloppy
    annotation the rule is right to reject), ``annotation: plan ignores goal`` (the plan never
    refers to the objects of a failing conjunct), ``annotation: goal not in task description``
    (the BDDL goal asks for something the task text the annotator saw does not mention),
    ``simulator gap: effect`` (the plan handles the objects but the modelled effects do not
    reach the goal).
    """
    from gala_core.grounding import singular

    reason = row.get("first_failure_reason")
    if reason and reason != "empty plan":
        step = row.get("first_failure_step")
        detail = f"step {step}: {reason}"
        if reason.startswith(_NAMES_NOTHING):
            return "annotation: step names nothing in the scene", detail
        if "not within reach" in reason:
            return "simulator gap: reach (the plan acts where it did not walk to)", detail
        rule = re.sub(r"[a-z_]+\.n\.\d+_\d+|'[^']*'|\(.*?\)", "X", reason)
        return f"simulator gap: {rule}", detail
    unsat = row.get("unsatisfied") or []
    if not unsat:
        return "ok", ""
    grounded, instances = set(), set()
    for rec in json.loads(row.get("trace") or "[]"):
        for arg in rec.get("args", []):
            for inst in [arg.get("instance")] + list(arg.get("group", [])):
                if inst:
                    instances.add(inst)
                    grounded |= set(inst.split(".n.")[0].split("_"))
    m = _GOAL_SENTENCE_RE.search(task or "")
    goal_words = {singular(w) for w in re.findall(r"[a-z]+", (m.group(1) if m else task).lower())}
    first = unsat[0]
    lemmas = _conjunct_lemmas(first)
    if lemmas and not (lemmas & grounded):
        return "annotation: plan ignores goal", first
    if problem is not None:
        cats = set(re.findall(r"([A-Za-z_]+\.n\.\d+)", first))
        untouched = sorted(i for i, c in problem.objects.items() if c in cats
                           and c not in ("floor.n.01", "agent.n.01") and i not in instances)
        if untouched:
            return ("annotation: plan leaves goal objects untouched",
                    f"{first}; never referred to: {', '.join(untouched)}")
    if lemmas and not all(w in goal_words for w in lemmas):
        return "annotation: goal not in task description", first
    return "simulator gap: effect", first


def gold_failure_report(samples: list[dict], scored: dict[str, list[dict]]) -> tuple[str, dict]:
    """Markdown listing every gold plan that is not fully executable or misses its goal."""
    from gala_core.bddl import parse_problem

    task_of = {s["sample_id"]: s["task"] for s in samples}
    bddl_of = {s["sample_id"]: (s["bddl"], s["bddl_path"]) for s in samples if s["bddl_ok"]}
    lines, counts = [], {}
    for source in ("gold", "gold_2"):
        rows = [r for r in scored.get(source, []) if r["excluded"] is None]
        if not rows:
            continue
        failing = []
        for r in rows:
            if r["exec"] == 1.0 and r["corr"] == 1.0:
                continue
            text, path = bddl_of[r["sample_id"]]
            cause, detail = classify_failure(r, task_of.get(r["sample_id"], ""),
                                             parse_problem(text, path))
            failing.append((cause, r["sample_id"], detail))
        tally: dict[str, int] = {}
        for cause, _, _ in failing:
            tally[cause] = tally.get(cause, 0) + 1
        counts[source] = {"plans": len(rows), "failing": len(failing),
                          "causes": dict(sorted(tally.items(), key=lambda kv: -kv[1]))}
        lines += [f"## {SOURCE_TITLES[source]}: {len(failing)} of {len(rows)} plans not fully "
                  "executable or missing the goal", "", "| cause | plans |", "|---|---:|"]
        lines += [f"| {c} | {n} |" for c, n in counts[source]["causes"].items()]
        lines += ["", "| sample | cause | detail |", "|---|---|---|"]
        lines += [f"| {sid} | {cause} | {detail.replace('|', '/')} |"
                  for cause, sid, detail in sorted(failing)]
        lines.append("")
    return "\n".join(lines), counts
