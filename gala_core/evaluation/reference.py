"""Reference-relative evidence for the Corr judge: the candidate against the gold plans.

People judged ActPlan-1K's plans against the task and the reference plans, not against the
BDDL goal (``../shared/design/corr.md``): they accept a plan that does what a gold plan does
even where the goal check fails, and reject one that reaches the goal by means no reference
uses. These features read that from the simulator's results under whatever reading produced
them (strict, faithful, intended), by generic rules only (no activity, scene or object name):

- **final state** (:func:`state_match`): what the candidate's final state changed from
  ``:init`` (facts added, facts removed) against what each reference's changed, over the
  task's objects (the goal's, less floors and the agent), with interchangeable instances (one
  category) renamed one to one by an optimal assignment
  (:func:`scipy.optimize.linear_sum_assignment`), so two plans that fill different cups of
  one set agree; recall, precision and F1 against the best-matching reference;
- **what the candidate adds** (:func:`extras`): a switch-on of a category no reference
  switches on, a step not written as one flat action call (``repeat(``, ``repeat(grab(x))``,
  a comment, a lone ``)``), a step with a verb no reference uses, a thing put somewhere (a bin, a drawer) where no reference puts that kind of
  thing, categories it acts on that no reference touches, and containers a reference opens
  that it uses without opening (:func:`unopened_containers`);
- **quantity** (:func:`quantities`): an instance count the task text names ("two plates")
  against how many instances of that category the candidate acts on, and the instances the
  references move against those the candidate moves, category by category.

:func:`reference_features` returns :data:`REFERENCE_FEATURES`; every value is a share in
[0, 1] or a small count clipped to :data:`MAX_COUNT`, neutral (no evidence) without a reference.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence

#: What :func:`reference_features` returns (see the module docstring).
REFERENCE_FEATURES = (
    "ref_state_recall", "ref_state_precision", "ref_state_f1", "ref_state_all_recall",
    "extra_switch_on", "format_steps", "extra_verb_share", "extra_placements",
    "extra_object_share", "unopened_containers", "text_count_shortfall", "ref_count_shortfall",
)
#: Counts are clipped here (a plan with five extra placements is as wrong as one with three).
MAX_COUNT = 3
PLACEMENT_FACTS = frozenset({"ontop", "inside", "onfloor", "under", "nextto", "touching"})
#: Verbs that put a thing somewhere (``gala_core.evaluation.negatives.PLACING_VERBS``).
_PLACING = ("place_inside", "place_on_top", "place_next_to", "place_under", "place_on_floor")
_NUMBER_WORDS = {"two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
                 "nine": 9, "ten": 10, "eleven": 11, "twelve": 12, "pair": 2, "couple": 2,
                 "both": 2}
# a number followed by up to three words (adjectives before the noun: "two clean plates")
_COUNT_RE = re.compile(r"\b(\d{1,2}|" + "|".join(_NUMBER_WORDS) + r")\b((?:\s+[a-z_-]+){1,3})")
# one flat action call: ``verb(arg, ...)``; anything else (a loop, a macro, a comment, a
# bracket left over from one) is not an action
_ACTION_RE = re.compile(r"^\s*[A-Za-z_][\w.\-]*\s*\([^()]*\)\s*$")


def _category(objects: Mapping[str, str], inst: str) -> str:
    return objects.get(inst, inst)


def _ignored(category: str) -> bool:
    return category.startswith(("floor", "agent"))


def delta(final_facts: Iterable[tuple], init_facts: Iterable[tuple]) -> set[tuple]:
    """What a plan changed: ``("+", *fact)`` for every fact it added, ``("-", *fact)`` for
    every fact of ``:init`` it removed."""
    final, init = set(final_facts), set(init_facts)
    return {("+", *f) for f in final - init} | {("-", *f) for f in init - final}


def _signature(facts: Iterable[tuple], inst: str, objects: Mapping[str, str]) -> Counter:
    """The changed facts naming ``inst``, with ``inst`` blanked and the other arguments read
    as categories: what an instance went through, whichever instance it is."""
    sig: Counter = Counter()
    for f in facts:
        args = f[2:]
        if inst in args:
            sig[(f[0], f[1], args.index(inst),
                 tuple("*" if a == inst else _category(objects, a) for a in args))] += 1
    return sig


def _start_states(init_facts: Iterable[tuple]) -> dict[str, frozenset[str]]:
    """Each instance's one-argument ``:init`` facts (stained, burnt, frozen, open, ...)."""
    states: dict[str, set[str]] = {}
    for f in init_facts:
        if len(f) == 2:
            states.setdefault(f[1], set()).add(f[0])
    return {i: frozenset(s) for i, s in states.items()}


def rename(cand: set[tuple], ref: set[tuple], objects: Mapping[str, str],
           init_facts: Iterable[tuple] = ()) -> dict[str, str]:
    """A one-to-one renaming of the candidate's instances onto the reference's, category by
    category, that makes the two sets of changed facts agree most: the optimal assignment on
    the size of the two signatures' difference (identity wins ties).

    Only instances that start alike are interchangeable: one category's instances are
    renamed among those with the same one-argument ``init_facts`` (a burnt cookie is not an
    unburnt one; a counterfactual task's twist is often exactly that difference)."""
    import numpy as np
    from scipy.optimize import linear_sum_assignment

    start = _start_states(init_facts)
    by_cat: dict[tuple, list[str]] = {}
    for inst, cat in sorted(objects.items()):
        by_cat.setdefault((cat, start.get(inst, frozenset())), []).append(inst)
    mentioned = {a for f in cand | ref for a in f[2:]}
    mapping: dict[str, str] = {}
    for members in by_cat.values():
        insts = [i for i in members if i in mentioned]
        if len(insts) < 2:
            continue
        cs = [_signature(cand, i, objects) for i in insts]
        rs = [_signature(ref, i, objects) for i in insts]
        cost = np.array([[sum(((c - r) + (r - c)).values()) + (1e-3 if a != b else 0.0)
                          for b, r in zip(insts, rs)] for a, c in zip(insts, cs)])
        rows, cols = linear_sum_assignment(cost)
        mapping.update({insts[i]: insts[j] for i, j in zip(rows, cols) if i != j})
    return mapping


def _renamed(facts: set[tuple], mapping: Mapping[str, str]) -> set[tuple]:
    return {(f[0], f[1], *(mapping.get(a, a) for a in f[2:])) for f in facts}


def _prf(cand: set[tuple], ref: set[tuple]) -> tuple[float, float, float]:
    common = len(cand & ref)
    recall = common / len(ref) if ref else 1.0
    precision = common / len(cand) if cand else (1.0 if not ref else 0.0)
    f1 = 2 * recall * precision / (recall + precision) if recall + precision else 0.0
    return recall, precision, f1


def _on(facts: set[tuple], objs: set[str]) -> set[tuple]:
    return {f for f in facts if objs & set(f[2:])}


def state_match(problem, task_objects: set[str], plan_facts: set[tuple],
                ref_facts: Sequence[set[tuple]], init_facts: set[tuple]) -> dict[str, float]:
    """Final state against the references': recall, precision and F1 of the candidate's
    changed facts over ``task_objects`` against the best-matching reference's (instances
    renamed by :func:`rename`), and the recall over everything that reference changed.

    Args:
        problem: the parsed BDDL problem (its ``objects``: instance -> category).
        task_objects: the instances the comparison is restricted to.
        plan_facts: the candidate's final facts; ``ref_facts``: each reference's.
        init_facts: the ``:init`` facts (what neither plan did is not compared).
    """
    cand = {f for f in delta(plan_facts, init_facts) if not _has_agent(f, problem.objects)}
    best = None
    for facts in ref_facts:
        ref = {f for f in delta(facts, init_facts) if not _has_agent(f, problem.objects)}
        mapped = _renamed(cand, rename(cand, ref, problem.objects, init_facts))
        r, p, f1 = _prf(_on(mapped, task_objects), _on(ref, task_objects))
        r_all = _prf(mapped, ref)[0]
        if best is None or (f1, r_all) > (best[2], best[3]):
            best = (r, p, f1, r_all)
    if best is None:
        return {"ref_state_recall": 0.0, "ref_state_precision": 0.0, "ref_state_f1": 0.0,
                "ref_state_all_recall": 0.0}
    return dict(zip(("ref_state_recall", "ref_state_precision", "ref_state_f1",
                     "ref_state_all_recall"), best))


def _has_agent(fact: tuple, objects: Mapping[str, str]) -> bool:
    return any(_category(objects, a).startswith("agent") for a in fact[2:])


def _step_categories(rec: dict, objects: Mapping[str, str]) -> list[str]:
    """Categories of a step's arguments (the instance it grounded to, else its text)."""
    out = []
    for a in rec.get("args") or []:
        inst = a.get("instance")
        out.append(_category(objects, inst) if inst else str(a.get("arg", "")).strip().lower())
    return out


def _acted_on(trace: Iterable[dict], objects: Mapping[str, str], verb: str) -> set[str]:
    """Categories a plan applies ``verb`` to (switch_on, open), attempted steps too: the
    intent is what a person sees."""
    return {cats[0] for rec in trace if rec.get("verb") == verb
            for cats in [_step_categories(rec, objects)] if cats}


def _placements(trace: Iterable[dict], objects: Mapping[str, str]) -> set[tuple[str, str, str]]:
    """(verb, moved category, target category) of every executed placing step; the trace
    records the moved object first."""
    out = set()
    for rec in trace:
        if rec.get("ok") and rec.get("verb") in _PLACING:
            cats = _step_categories(rec, objects)
            if len(cats) >= 2:
                out.add((rec["verb"], cats[0], cats[1]))
    return out


def _touched(trace: Iterable[dict], objects: Mapping[str, str]) -> set[str]:
    return {c for rec in trace if rec.get("ok") for c in _step_categories(rec, objects)
            if not _ignored(c)}


def _containers_used(trace: Iterable[dict], objects: Mapping[str, str],
                     init_inside: Mapping[str, str]) -> set[str]:
    """Categories a plan uses as a container: the target of a ``place_inside``, the container
    an object it grabs starts inside (``:init``), or one it closes."""
    used: set[str] = set()
    for rec in trace:
        verb = rec.get("verb")
        args = rec.get("args") or []
        if verb == "place_inside" and len(args) >= 2 and args[1].get("instance"):
            used.add(_category(objects, args[1]["instance"]))
        elif verb == "grab" and args and args[0].get("instance") in init_inside:
            used.add(_category(objects, init_inside[args[0]["instance"]]))
        elif verb == "close":
            used.update(_step_categories(rec, objects)[:1])
    return used


def unopened_containers(problem, plan_trace: Sequence[dict],
                        ref_traces: Sequence[Sequence[dict]]) -> int:
    """Containers a reference opens that the candidate uses without ever opening: a person
    reading the plan against the reference sees things put into, or taken out of, a closed
    fridge. BDDL's ``:init`` rarely says a container is closed: under ``closed_default:
    explicit`` the simulator cannot tell, under ``openable`` only where the taxonomy calls
    the thing openable; the references tell in either case."""
    objects = problem.objects
    ref_open = set().union(*(_acted_on(t, objects, "open") for t in ref_traces))
    if not ref_open:
        return 0
    init_inside = {lit.atom.args[0]: lit.atom.args[1] for lit in problem.init
                   if lit.atom.predicate == "inside" and len(lit.atom.args) == 2
                   and lit.positive}
    missing = (_containers_used(plan_trace, objects, init_inside) & ref_open) \
        - _acted_on(plan_trace, objects, "open")
    return len(missing)


def extras(problem, plan_trace: Sequence[dict], ref_traces: Sequence[Sequence[dict]]
           ) -> dict[str, float]:
    """What the candidate adds relative to every reference (see the module docstring)."""
    objects = problem.objects
    n = len(plan_trace)
    ref_on = set().union(*(_acted_on(t, objects, "switch_on") for t in ref_traces))
    ref_verbs = {rec.get("verb", "") for t in ref_traces for rec in t}
    ref_places = set().union(*(_placements(t, objects) for t in ref_traces)) if ref_traces \
        else set()
    # a kind of thing put where no reference puts that kind of thing (thrown away, hidden)
    ref_pairs = {(m, t) for _, m, t in ref_places}
    ref_touched = set().union(*(_touched(t, objects) for t in ref_traces)) if ref_traces \
        else set()
    plan_touched = _touched(plan_trace, objects)
    extra_places = {(m, t) for _, m, t in _placements(plan_trace, objects)} - ref_pairs
    return {
        "extra_switch_on": float(min(MAX_COUNT, len(
            _acted_on(plan_trace, objects, "switch_on") - ref_on))),
        "format_steps": float(min(MAX_COUNT, sum(not _ACTION_RE.match(str(rec.get("raw", "")))
                                                 for rec in plan_trace))),
        "extra_verb_share": (sum(rec.get("verb", "") not in ref_verbs for rec in plan_trace) / n
                             if n and ref_traces else 0.0),
        "extra_placements": float(min(MAX_COUNT, len(extra_places))) if ref_traces else 0.0,
        "extra_object_share": (len(plan_touched - ref_touched) / len(plan_touched)
                               if plan_touched and ref_traces else 0.0),
        "unopened_containers": float(min(MAX_COUNT, unopened_containers(problem, plan_trace,
                                                                        ref_traces))),
    }


def _words(category: str) -> set[str]:
    """The words a category goes by: its lemma (``dish_towel`` -> dish_towel, towel) and the
    taxonomy's aliases."""
    from gala_core.data import taxonomy

    names = {category.split(".n.")[0], *taxonomy.aliases(category)}
    out = set()
    for name in names:
        name = name.lower()
        out |= {name, name.replace("_", " "), name.split("_")[-1]}
    return out


def _singular(word: str) -> str:
    for suffix, repl in (("ies", "y"), ("ches", "ch"), ("shes", "sh"), ("xes", "x"),
                         ("ses", "s"), ("s", "")):
        if word.endswith(suffix) and len(word) > len(suffix) + 1:
            return word[: -len(suffix)] + repl
    return word


def text_counts(task: str, categories: Iterable[str]) -> dict[str, int]:
    """Category -> the instance count the task text names for it ("put two plates ..."):
    a number word or numeral followed within three words by a name of the category."""
    counts: dict[str, int] = {}
    cats = sorted(set(categories))
    names = {c: _words(c) for c in cats}
    for m in _COUNT_RE.finditer((task or "").lower()):
        n = int(m.group(1)) if m.group(1).isdigit() else _NUMBER_WORDS[m.group(1)]
        following = m.group(2).split()
        for k in range(len(following)):
            word = _singular(following[k].strip("-_"))
            pair = " ".join(following[max(0, k - 1): k + 1])
            hit = [c for c in cats if word in names[c] or _singular(pair) in names[c]]
            if hit and n >= 2:
                for c in hit:
                    counts[c] = max(counts.get(c, 0), n)
                break
    return counts


def _acted_instances(trace: Iterable[dict], objects: Mapping[str, str], verbs=None
                     ) -> Counter:
    """Category -> how many distinct instances the plan's executed steps act on (a group
    binding counts each member); ``verbs``: only those verbs."""
    seen: set[str] = set()
    for rec in trace:
        if not rec.get("ok") or rec.get("verb") == "walk_to":
            continue
        if verbs is not None and rec.get("verb") not in verbs:
            continue
        args = (rec.get("args") or [])[:1]  # the thing acted on, not where it goes
        for a in args:
            seen |= {i for i in [a.get("instance"), *a.get("group", [])] if i}
    return Counter(_category(objects, i) for i in seen)


def quantities(problem, task: str | None, plan_trace: Sequence[dict],
               ref_traces: Sequence[Sequence[dict]]) -> dict[str, float]:
    """``text_count_shortfall``: over the categories the task text counts, the mean share of
    the named instances the candidate does not act on; ``ref_count_shortfall``: the share of
    the instances the references move (best reference) that the candidate does not move,
    counted per category."""
    objects = problem.objects
    acted = _acted_instances(plan_trace, objects)
    named = text_counts(task or "", {c for c in objects.values() if not _ignored(c)})
    text_short = (sum(max(0, n - acted.get(c, 0)) / n for c, n in named.items()) / len(named)
                  if named else 0.0)
    moved = _acted_instances(plan_trace, objects, _PLACING)
    shorts = []
    for t in ref_traces:
        ref_moved = _acted_instances(t, objects, _PLACING)
        total = sum(ref_moved.values())
        if total:
            shorts.append(sum(max(0, n - moved.get(c, 0)) for c, n in ref_moved.items())
                          / total)
    return {"text_count_shortfall": text_short,
            "ref_count_shortfall": min(shorts) if shorts else 0.0}


def task_objects(problem, lits) -> set[str]:
    """The instances the goal names, less floors, rooms and the agent."""
    return {a for atom, _ in lits for a in atom.args
            if a in problem.objects and not _ignored(problem.objects[a])}


def reference_features(problem, lits, plan_result, ref_results: Sequence, task: str | None = None
                       ) -> dict[str, float]:
    """:data:`REFERENCE_FEATURES` of one candidate.

    Args:
        problem: the instance's parsed BDDL problem.
        lits: its goal literals (:func:`gala_core.evaluation.goals.goal_literals`).
        plan_result: the candidate's simulation result.
        ref_results: the references' simulation results (None entries are skipped); none:
            the reference-relative features are 0.
        task: the task text (for :func:`text_counts`), or None.
    """
    from gala_core.evaluation.simulator import WorldState

    refs = [r for r in ref_results if r is not None]
    init = WorldState.from_problem(problem).facts
    out = state_match(problem, task_objects(problem, lits), set(plan_result.final_state.facts),
                      [set(r.final_state.facts) for r in refs], set(init))
    out.update(extras(problem, plan_result.trace, [r.trace for r in refs]))
    out.update(quantities(problem, task, plan_result.trace, [r.trace for r in refs]))
    return {k: float(out[k]) for k in REFERENCE_FEATURES}
