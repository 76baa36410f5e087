"""Reports on the scores: agreement with the human labels and the gold-plan failure causes.

- **Agreement**: each automatic judge (simulator Corr, "Corr and Exec = 1", "LCS >= t")
  against the human correctness labels of the shipped GPT-4V / Gemini plans, as MCC, accuracy
  and a confusion matrix, pooled, per model and per split.
- **Gold failures**: every gold plan that is not fully executable or misses its BDDL goal,
  with its cause (annotation slip vs simulator gap), so that a reader can see how far the
  strict check can be trusted.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gala_core.data.datasets.actplan1k import LABELS, SOURCE_TITLES
from gala_core.data.io import write_json, write_text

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


def agreement_pairs_csv(samples: list[dict], scored: dict[str, list[dict]], t: float) -> str:
    """One row per labelled shipped plan: human label beside both judges (for dvc plots)."""
    def yes(b: bool) -> str:
        return "correct" if b else "wrong"

    out = ["source,sample_id,split,human,simulator,lcs_judge"]
    for src, r, label in labelled_rows(samples, scored):
        out.append(f"{src},{r['sample_id']},{r['split']},{yes(label)},"
                   f"{yes(bool(r['corr']))},{yes(r['lcs'] >= t)}")
    return "\n".join(out) + "\n"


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
    from gala_core.evaluation.grounding import singular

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
    from gala_core.data.bddl import parse_problem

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
