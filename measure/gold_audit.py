"""Train-only audit of the gold plans that miss their BDDL goal (issue 30, part 3).

    python measure/gold_audit.py [--root DATA] [--readings strict intended]
        [--out results/gold_audit]

Scores both gold styles of ActPlan-1K **train** with the evaluate stage's own code
(``params.yaml: evaluate``; the first reading is the default one, others are reported beside
it) and gives each failing gold plan one class, by checkable rules applied in this order to
its unsatisfied goal conjuncts (:func:`classify`):

1. ``plan_misses_goal``: some object of an unsatisfied conjunct (an instance it names, or one
   of a category it quantifies over; floors left out) is never acted on: no step grounds an
   argument to it, and no argument names it (its category's lemma head word or a taxonomy
   alias, without an index or with its own: ``carton_1`` does not name carton 2). No reading
   of the plan's steps makes that conjunct true. Or (quantity) an unsatisfied conjunct needs
   every instance of a category (``forall``, ``forpairs``: the smaller side's count of each) or
   ``n`` of them (``forn``, ``fornpairs``), and the plan's steps, as the default reading
   grounds them, act on fewer distinct instances of it, none through a plural argument, and
   every argument of the plan grounded to something: the plan moves two of three pads
   (:func:`quantity_short`).
2. ``parse``: a step is no ``verb(args)`` call, or its verb is unknown.
3. ``grounding``: a step names an object the grounder matched to nothing, or an object of an
   unsatisfied conjunct is named by the plan but no step grounded to it.
4. ``semantics``: otherwise: the plan acts on every unsatisfied conjunct's objects, every step
   parsed and grounded, and the rules' effects still leave the conjunct false.

Also: gold goal reach and Exec (mean, and plans whose every step executes) per style under
each reading, and another activity's gold plan reaching
the goal (``gala_core.evaluation.negatives``, kind ``other_activity``). Samples whose goal
names an object declared nowhere else are excluded by evaluate with their reason and counted.
Val is not read. Writes ``OUT.json`` and ``OUT.md`` with ``provenance.write_results``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from collections import Counter
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.data import taxonomy  # noqa: E402
from gala_core.data.bddl import parse_problem  # noqa: E402
from gala_core.evaluation import metrics as ev  # noqa: E402
from gala_core.evaluation.grounding import normalise_text  # noqa: E402
from gala_core.evaluation.negatives import make_negatives  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import write_results  # noqa: E402

CLASSES = ("plan_misses_goal", "parse", "grounding", "semantics")
STYLES = ("gold_1", "gold_2")
_INSTANCE_RE = re.compile(r"\??([a-z0-9_\-']+\.n\.\d+)_(\d+)")
_VARIABLE_RE = re.compile(r"\?([a-z0-9_\-']+\.n\.\d+)(?![_\d])")
_SKIP = ("floor.n.01", "agent.n.01")


def literal_objects(conjunct: str, objects: dict[str, str]) -> set[str]:
    """The instances an unsatisfied conjunct is about: those it names, and every instance of
    a category it quantifies over (floors and the agent left out)."""
    found = {f"{c}_{k}" for c, k in _INSTANCE_RE.findall(conjunct)}
    cats = set(_VARIABLE_RE.findall(conjunct))
    found |= {o for o, c in objects.items() if c in cats}
    return {o for o in found if o in objects and objects[o] not in _SKIP}


_QUANTIFIER_RE = re.compile(
    r"\((forall|forpairs|forn|fornpairs)\s+(\d+\s+)?\(\?[^\s()]+\s+-\s+([^\s()]+)\)"
    r"(\s*\(\?[^\s()]+\s+-\s+([^\s()]+)\))?")


def needed_counts(conjunct: str, objects: dict[str, str]) -> dict[str, int]:
    """Instances of each category a conjunct's counting quantifiers need (floors and the agent
    left out): all of them for ``forall``, the smaller side's count for ``forpairs``, ``n`` for
    ``forn`` / ``fornpairs``. ``exists`` needs one of any, so it sets no count."""
    have: dict[str, int] = {}
    for c in objects.values():
        have[c] = have.get(c, 0) + 1
    need: dict[str, int] = {}
    for q, n, cat1, _, cat2 in _QUANTIFIER_RE.findall(conjunct[:5000]):
        cats = [c for c in (cat1, cat2) if c]
        if q in ("forn", "fornpairs"):
            k = int(n)
        elif q == "forpairs":
            k = min(have.get(c, 0) for c in cats)
        else:
            k = have.get(cat1, 0)
        for c in cats:
            if c not in _SKIP:
                need[c] = max(need.get(c, 0), min(k, have.get(c, 0)))
    return need


def quantity_short(conjunct: str, objects: dict[str, str], grounded: set[str],
                   grouped: set[str]) -> bool:
    """Whether the plan acts on fewer instances of a category than ``conjunct`` needs
    (:func:`needed_counts`), no plural argument of the plan standing for all of them
    (``grouped``: categories some step grounded as a group)."""
    for cat, k in needed_counts(conjunct, objects).items():
        acted = sum(1 for o in grounded if objects.get(o) == cat)
        if cat not in grouped and acted < k:
            return True
    return False


def _names(category: str) -> set[str]:
    """Words that name a category in a plan: its lemma's head word and its aliases."""
    lemma = category.split(".n.")[0].lower()
    return {lemma.split("_")[-1], lemma, *(a.lower() for a in taxonomy.aliases(category))}


_INDEXED_RE = re.compile(r"^(?P<base>.*?[a-z])_?(?P<k>\d+)$")


def _mentions(texts: set[str], inst: str, category: str) -> bool:
    """Whether an argument text names ``inst``: its category's name, without an index or with
    ``inst``'s own (``carton_1`` names carton 1 only, ``carton`` every carton)."""
    k = inst.rsplit("_", 1)[-1]
    names = _names(category)
    for text in texts:
        m = _INDEXED_RE.match(text)
        base, idx = (m.group("base"), m.group("k")) if m else (text, None)
        words = set(base.split("_")) | {base}
        if words & names and idx in (None, k):
            return True
    return False


def classify(row: dict, objects: dict[str, str]) -> tuple[str, str]:
    """(class, the unsatisfied conjunct that decided it) of a failing plan's EVAL row."""
    trace = json.loads(row["trace"] or "[]")
    grounded: set[str] = set()
    grouped: set[str] = set()
    texts: set[str] = set()
    unmatched = False
    parse_bad = False
    for rec in trace:
        if not rec.get("verb") or not rec.get("known", True):
            parse_bad = True
        for arg in rec.get("args", []):
            grounded.update([arg["instance"]] if arg.get("instance") else [])
            grounded.update(arg.get("group", []))
            grouped.update(objects.get(o, "") for o in arg.get("group", []))
            unmatched |= arg.get("instance") is None and str(arg.get("how", "")).startswith(
                "no-match")
            texts.add(normalise_text(arg.get("arg", "")))
    unsat = list(row["unsatisfied"])
    named_only = None
    for conj in unsat:
        # an argument that matched nothing may be a missing instance: then no quantity verdict
        if not unmatched and quantity_short(conj, objects, grounded, grouped):
            return "plan_misses_goal", conj
        for o in sorted(literal_objects(conj, objects)):
            if o in grounded:
                continue
            if not _mentions(texts, o, objects[o]):
                return "plan_misses_goal", conj
            named_only = named_only or conj
    if parse_bad:
        return "parse", unsat[0] if unsat else ""
    if unmatched or named_only is not None:
        return "grounding", named_only or (unsat[0] if unsat else "")
    return "semantics", unsat[0] if unsat else ""


def _rows(samples: list[dict], plans: dict[str, list[str]], cfg: dict) -> list[dict]:
    return ev.score_samples([s for s in samples if s["sample_id"] in plans], plans, {},
                            {**cfg, "judge": "goal"}, progress=False, desc="audit")


def audit(samples: list[dict], cfg: dict, readings: list[str]) -> dict:
    train = [s for s in samples if s["split"] == "train"]
    by_id = {s["sample_id"]: s for s in train}
    out: dict = {"split": "train", "readings": {}}
    for k, reading in enumerate(readings):
        run_cfg = {**cfg, "simulator": {**cfg["simulator"], "reading": reading}}
        block: dict = {"goal_reached": {}, "excluded": {}}
        failing: list[dict] = []
        for col in STYLES:
            rows = _rows(train, {s["sample_id"]: s[col] for s in train if s[col]}, run_cfg)
            scored = [r for r in rows if r["excluded"] is None]
            block["excluded"][col] = dict(sorted(Counter(
                r["excluded"].split(":")[0] for r in rows if r["excluded"]).items()))
            block["goal_reached"][col] = {"n": len(scored),
                                          "rate": _rate(sum(r["goal"] for r in scored),
                                                        len(scored))}
            block.setdefault("executable", {})[col] = {
                "mean_exec": _rate(sum(r["exec"] for r in scored), len(scored)),
                "every_step": sum(r["exec"] >= 1.0 for r in scored)}
            if k == 0:  # the failing plans are classified under the default reading
                for r in scored:
                    if r["goal"] != 1.0:
                        problem = parse_problem(by_id[r["sample_id"]]["bddl"], r["sample_id"])
                        cls, lit = classify(r, problem.objects)
                        failing.append({"sample_id": r["sample_id"], "style": col,
                                        "class": cls, "unsatisfied_literal": lit,
                                        "n_unsatisfied": len(r["unsatisfied"]),
                                        "first_failure_reason": r["first_failure_reason"]})
        both = [block["goal_reached"][c] for c in STYLES]
        n = sum(b["n"] for b in both)
        block["goal_reached"]["both"] = {"n": n, "rate": _rate(
            sum(round(b["rate"] * b["n"]) for b in both), n)}
        hits = n_other = 0
        for col in STYLES:
            negs = make_negatives(train, col, seed=0, kinds=("other_activity",))
            rows = _rows(train, {g["sample_id"]: g["plan"] for g in negs}, run_cfg)
            scored = [r for r in rows if r["excluded"] is None]
            hits += sum(r["goal"] == 1.0 for r in scored)
            n_other += len(scored)
        block["other_activity_goal_reached"] = {"n": n_other, "rate": _rate(hits, n_other)}
        if k == 0:
            block["failing"] = sorted(failing, key=lambda f: (f["style"], f["sample_id"]))
            block["failing_by_class"] = {c: sum(f["class"] == c for f in failing)
                                         for c in CLASSES}
            block["failing_by_class_and_style"] = {
                col: dict(Counter(f["class"] for f in failing if f["style"] == col))
                for col in STYLES}
            fixable = len(failing) - block["failing_by_class"]["plan_misses_goal"]
            block["ceiling_if_every_other_class_fixed"] = _rate(
                sum(round(b["rate"] * b["n"]) for b in both) + fixable, n)
        out["readings"][reading] = block
        print(reading, json.dumps({k2: v for k2, v in block.items() if k2 != "failing"}))
    out["default_reading"] = readings[0]
    out["targets"] = {"gold_goal_reached_train_both_styles": ">= 0.65",
                      "other_activity_goal_reached": "<= 0.03"}
    return out


def _rate(part: float, whole: int) -> float | None:
    return round(part / whole, 4) if whole else None


def markdown(report: dict) -> str:
    d = report["default_reading"]
    lines = ["# Gold audit, ActPlan-1K train (issue 30)", "",
             f"Written by `measure/gold_audit.py` at revision `{report.get('git_revision')}`. "
             f"The failing plans are classified under the default reading (`{d}`); the rules are "
             "in the script's docstring (plan misses the goal as written: an object of an "
             "unsatisfied conjunct that no step touches or names, or fewer instances acted on "
             "than the conjunct counts).", "",
             "| reading | gold_1 reach | gold_2 reach | both | another activity's gold plan |",
             "|---|---:|---:|---:|---:|"]
    for reading, b in report["readings"].items():
        g = b["goal_reached"]
        lines.append(f"| {reading} | {g['gold_1']['rate']} (n={g['gold_1']['n']}) | "
                     f"{g['gold_2']['rate']} (n={g['gold_2']['n']}) | {g['both']['rate']} | "
                     f"{b['other_activity_goal_reached']['rate']} "
                     f"(n={b['other_activity_goal_reached']['n']}) |")
    b = report["readings"][d]
    ex = b["executable"]
    lines += ["", f"Exec under `{d}`: " + "; ".join(
        f"{col} mean {ex[col]['mean_exec']}, every step executes in {ex[col]['every_step']} of "
        f"{b['goal_reached'][col]['n']}" for col in STYLES) + "."]
    lines += ["", "Excluded by evaluate, with their reason (plans per style): "
              + "; ".join(f"{col}: {b['excluded'][col]}" for col in STYLES) + ".", "",
              "| class | failing plans |", "|---|---:|"]
    lines += [f"| {c} | {n} |" for c, n in b["failing_by_class"].items()]
    lines += ["", f"Reach if every failure but `plan_misses_goal` were fixed: "
              f"{b['ceiling_if_every_other_class_fixed']}.", "",
              "| sample | style | class | unsatisfied literal |", "|---|---|---|---|"]
    lines += [f"| {f['sample_id']} | {f['style']} | {f['class']} | `{f['unsatisfied_literal']}` |"
              for f in b["failing"]]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--readings", nargs="+", default=None,
                    help="readings to measure; the first classifies (default: params' one)")
    ap.add_argument("--out", default=str(REPO / "results" / "gold_audit"))
    a = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    cfg["simulator"] = dict(cfg.get("simulator") or {})
    readings = a.readings or [cfg["simulator"]["reading"]]
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    report = audit(samples, cfg, readings)
    out = Path(a.out)
    write_results(out.with_suffix(".json"), report)
    stamped = json.loads(out.with_suffix(".json").read_text())
    out.with_suffix(".md").write_text(markdown(stamped))
    print(f"wrote {out}.json / .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
