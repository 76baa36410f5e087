"""Reports on the scores: agreement with the human labels and the gold-plan failure causes.

- **Agreement**: each automatic judge against the human correctness labels of the shipped
  GPT-4V / Gemini plans: ``corr`` (the judge Table 1 reports), ``goal`` (the strict BDDL-goal
  check) and "LCS >= t" (ActPlan-1K's metric with ``t`` fit on the train split), as MCC,
  accuracy, AUROC where the judge has a score, the confusion matrix and the judged-correct rate
  beside the human one; pooled, per model, per split and per split and model.
- **Gold vs gold**: each gold style scored against the other style's reference; people wrote
  both as correct solutions, so a trustworthy judge accepts nearly all of them where the
  simulator executes them (Exec >= 0.95).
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

from gala_core.data.io import write_json, write_text
from gala_core.data.sources import LABELS, SOURCE_TITLES

JUDGE_TITLES = {"corr": "Corr (judge)", "goal": "Goal (strict BDDL)", "lcs_threshold": "LCS >= t"}
GOLD_EXEC_MIN = 0.95  # the gold-vs-gold check counts instances the simulator executes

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
            "confusion": {"tp": tp, "fp": fp, "fn": fn, "tn": tn},
            "judged_rate": round((tp + fp) / n, 6) if n else None}


def auroc(scores: list[float], gold: list[bool]) -> float | None:
    """Area under the ROC curve (Mann-Whitney, ties count half); None with one class only."""
    pos = [s for s, g in zip(scores, gold) if g]
    neg = [s for s, g in zip(scores, gold) if not g]
    if not pos or not neg:
        return None
    order = sorted(range(len(scores)), key=lambda i: scores[i])
    ranks = [0.0] * len(scores)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and scores[order[j + 1]] == scores[order[i]]:
            j += 1
        for k in range(i, j + 1):
            ranks[order[k]] = (i + j) / 2 + 1
        i = j + 1
    rank_pos = sum(r for r, g in zip(ranks, gold) if g)
    return round((rank_pos - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)), 6)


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


def _judge_block(pairs: list[tuple], t: float) -> dict:
    """Every judge on one subset of (source, split, row, label) pairs."""
    gold = [p[3] for p in pairs]
    rows = [p[2] for p in pairs]
    out: dict[str, Any] = {"n": len(pairs),
                           "human_rate": round(sum(gold) / len(gold), 6) if gold else None}
    judged = {
        "corr": ([bool(r["corr"]) for r in rows],
                 [r["judge_score"] for r in rows] if all(r.get("judge_score") is not None
                                                         for r in rows) else None),
        "goal": ([bool(r["goal"]) for r in rows], [float(r["goal_progress"] or 0.0)
                                                   for r in rows]),
        "lcs_threshold": ([r["lcs"] >= t for r in rows], [float(r["lcs"]) for r in rows]),
    }
    for name, (pred, score) in judged.items():
        block = confusion(pred, gold)
        block["auroc"] = auroc(score, gold) if score is not None and pairs else None
        out[name] = block
    return out


def gold_check(scored: dict[str, list[dict]]) -> dict:
    """Judged-correct rates of the cross-style gold pairs (``CROSS_GOLD`` sources)."""
    from gala_core.evaluation.metrics import CROSS_GOLD

    out: dict[str, Any] = {"exec_min": GOLD_EXEC_MIN}
    for src in CROSS_GOLD:
        rows = [r for r in scored.get(src, []) if r["excluded"] is None]
        if not rows:
            continue
        block: dict[str, Any] = {}
        for split in ["all", *sorted({r["split"] for r in rows})]:
            sub = [r for r in rows if split == "all" or r["split"] == split]
            ran = [r for r in sub if (r["exec"] or 0.0) >= GOLD_EXEC_MIN]
            block[split] = {
                "n": len(sub), "n_exec_ok": len(ran),
                "judged_correct_exec_ok": round(sum(bool(r["corr"]) for r in ran) / len(ran), 6)
                if ran else None,
                "judged_correct": round(sum(bool(r["corr"]) for r in sub) / len(sub), 6),
                "goal": round(sum(bool(r["goal"]) for r in sub) / len(sub), 6)}
        out[src] = block
    return out


def agreement(samples: list[dict], scored: dict[str, list[dict]], fit_split: str = "train"
              ) -> dict:
    """Corr (the judge), Goal and "LCS >= t" vs the human labels of the shipped plans.

    ``t`` is chosen on ``fit_split`` only (pooled over both models) and applied everywhere;
    the judge itself was fitted on the train split by the ``fit-judge`` stage.
    """
    pairs = [(src, r["split"], r, label) for src, r, label in labelled_rows(samples, scored)]
    fit = [p for p in pairs if p[1] == fit_split]
    t = best_lcs_threshold([p[2]["lcs"] for p in fit], [p[3] for p in fit]) if fit else 0.8
    out: dict[str, Any] = {"lcs_threshold_t": t, "t_fit_on": fit_split,
                           "pooled": _judge_block(pairs, t)}
    for src in LABELS:
        out[src] = _judge_block([p for p in pairs if p[0] == src], t)
    for sp in sorted({p[1] for p in pairs}):
        out[f"split_{sp}"] = _judge_block([p for p in pairs if p[1] == sp], t)
        for src in LABELS:
            out[f"split_{sp}/{src}"] = _judge_block([p for p in pairs if p[1] == sp
                                                     and p[0] == src], t)
    out["gold_vs_gold"] = gold_check(scored)
    return out


def _fmt(v: float | None, pct: bool = False) -> str:
    if v is None:
        return "–"
    return f"{100 * v:.1f}" if pct else f"{v:.3f}"


def agreement_markdown(report: dict) -> str:
    lines = [f"Agreement with human correctness labels (LCS judge: LCS >= "
             f"{report['lcs_threshold_t']:.4f}, t fit on the {report['t_fit_on']} split; "
             "rates in %; AUROC from the judge's probability, goal progress and LCS).", "",
             "| plans | n | judge | human rate | judged rate | accuracy | MCC | AUROC | TP | FP "
             "| FN | TN |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for key, value in report.items():
        if not isinstance(value, dict) or "corr" not in value:
            continue
        for name, title in JUDGE_TITLES.items():
            j = value[name]
            c = j["confusion"]
            lines.append(f"| {key} | {j['n']} | {title} | {_fmt(value['human_rate'], True)} | "
                         f"{_fmt(j['judged_rate'], True)} | {_fmt(j['accuracy'])} | "
                         f"{j['mcc']:.3f} | {_fmt(j['auroc'])} | {c['tp']} | {c['fp']} | "
                         f"{c['fn']} | {c['tn']} |")
    gold = report.get("gold_vs_gold") or {}
    blocks = {k: v for k, v in gold.items() if isinstance(v, dict)}
    if blocks:
        from gala_core.evaluation.metrics import CROSS_GOLD_TITLES

        lines += ["", f"Gold vs gold: each gold style scored against the other style's "
                  f"reference; judged correct (Corr) where the simulator executes the plan "
                  f"(Exec >= {gold['exec_min']}) and overall, in %.", "",
                  "| pairs | split | n | n with Exec >= min | Corr where Exec >= min | Corr | "
                  "Goal |", "|---|---|---:|---:|---:|---:|---:|"]
        for src, block in blocks.items():
            for split, b in block.items():
                lines.append(f"| {CROSS_GOLD_TITLES.get(src, src)} | {split} | {b['n']} | "
                             f"{b['n_exec_ok']} | {_fmt(b['judged_correct_exec_ok'], True)} | "
                             f"{_fmt(b['judged_correct'], True)} | {_fmt(b['goal'], True)} |")
    return "\n".join(lines) + "\n"


def write_agreement(out_dir: str | Path, samples: list[dict], scored: dict[str, list[dict]],
                    fit_split: str = "train") -> dict:
    """agreement.json and agreement.md under ``out_dir``; returns the report."""
    report = agreement(samples, scored, fit_split=fit_split)
    write_json(report, Path(out_dir) / "agreement.json")
    write_text(agreement_markdown(report), Path(out_dir) / "agreement.md")
    return report


def agreement_summary(report: dict) -> str:
    """One line: MCC of each judge on the pooled labelled plans (and on val when present)."""
    pooled = report["pooled"]
    text = (f"agreement with human labels (n={pooled['n']}): Corr MCC "
            f"{pooled['corr']['mcc']:.3f}, Goal MCC {pooled['goal']['mcc']:.3f}, LCS>=t MCC "
            f"{pooled['lcs_threshold']['mcc']:.3f}")
    if "split_val" in report:
        v = report["split_val"]
        text += (f"; val: Corr MCC {v['corr']['mcc']:.3f} (judged "
                 f"{_fmt(v['corr']['judged_rate'], True)}% vs human "
                 f"{_fmt(v['human_rate'], True)}%)")
    gold = report.get("gold_vs_gold", {}).get("gold_2_vs_1", {}).get("all")
    if gold:
        text += (f"; gold style 2 vs 1 judged correct {_fmt(gold['judged_correct_exec_ok'], True)}%"
                 f" where Exec >= {GOLD_EXEC_MIN}")
    return text


def agreement_pairs_csv(samples: list[dict], scored: dict[str, list[dict]], t: float) -> str:
    """One row per labelled shipped plan: human label beside each judge (for dvc plots)."""
    def yes(b: bool) -> str:
        return "correct" if b else "wrong"

    out = ["source,sample_id,split,human,judge,goal,lcs_judge"]
    for src, r, label in labelled_rows(samples, scored):
        out.append(f"{src},{r['sample_id']},{r['split']},{yes(label)},{yes(bool(r['corr']))},"
                   f"{yes(bool(r['goal']))},{yes(r['lcs'] >= t)}")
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
            if r["exec"] == 1.0 and r["goal"] == 1.0:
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
