"""The Corr judge: is a plan a correct solution, as a person reading it would say?

The strict check (``goal``: the BDDL ``:goal`` holds in the simulator's final state) is exact
but brittle: a simulator gap or an annotation slip in the BDDL fails a plan that people accept,
and gold plans written as correct solutions reach their goal in about a third of the instances.
The judge compares the plan with the instance's *reference* gold plan, run through the same
simulator, so that what the simulator or the BDDL gets wrong costs both plans alike:

- **reference-relative goal literals**: the goal is expanded into ground literals (every
  binding of every quantifier, polarity through ``not`` / ``imply``); the literals that the
  reference's final state makes true although ``:init`` did not are what the reference
  *achieved*; ``achieved_recall`` is the share of them the plan's final state also makes true;
- **reference-relative conjuncts**: for each top-level goal conjunct the reference makes
  progress on, the plan's graded progress relative to the reference's (``rel_progress``;
  quantifiers make it blind to *which* cookie went where);
- **placements**: the goal's placement literals (``ontop`` / ``inside`` / ``onfloor`` /
  ``under`` / ``nextto``) that the reference achieved; a plan that achieves none of them never
  puts the goal objects where the goal wants them and is judged wrong whatever its score;
- **actions**: the reference's grounded ``(verb, object category)`` steps the plan also takes
  (``action_recall``), the plan's steps the reference takes (``action_precision``), the same
  for the categories touched, and the LCS of the two grounded step sequences (``glcs``: the
  plans with their wording removed);
- **trace and text**: Exec, where the first failure happens, the share of steps naming nothing
  in the scene, LCS (ActPlan-1K's) with its alignment split into recall and precision, and the
  length ratio;
- **unfinished plans** (:data:`UNFINISHED_FEATURES`): the goal's objects the plan touches and
  the reference's placing / grounded steps it executes, counted (a half plan does half);
  :data:`FAITHFUL_FEATURES`: the goal-state features again under the faithful reading (a second
  simulator pass, ``evaluate.judge_faithful_pass``).

:func:`judge_features` computes these from two simulation results; :class:`Judge` turns
them into a probability (logistic regression, the fitted coefficients in a small committed
JSON file, :data:`DEFAULT_MODEL`) and a verdict: correct when ``p >= threshold`` or the
reference-relative rule holds (:func:`matches_reference`: Exec >= 0.95 and every literal and
conjunct the reference reached is reached), unless the placement veto applies
(:func:`never_places`). ``corr`` is that verdict; ``goal`` stays the strict check. The judge never sees the label of the plan it scores; it is fitted by
:mod:`gala_core.evaluation.judge_fit` on the train split only.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from gala_core.data.bddl import Atom, Formula
from gala_core.errors import ConfigError
from gala_core.evaluation.goals import MAX_LITERALS, conjuncts, goal_literals  # noqa: F401
from gala_core.evaluation.reference import REFERENCE_FEATURES, reference_features

PLACEMENT_PREDICATES = frozenset({"ontop", "inside", "onfloor", "under", "nextto"})
#: The fitted judge that ``corr`` uses by default: package data, found in any install.
DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "resources" / "corr_judge.json"
JUDGES = ("learned", "goal", "relative_goal")


# -------------------------------------------------------------------------------- features

#: What the judge reads (see the module docstring).
FEATURES = (
    "exec", "fully_exec", "first_failure_at", "ungrounded_share", "goal", "goal_progress",
    "ref_goal_progress", "ref_achieved_none", "ref_places", "achieved_recall", "rel_progress",
    "placement_recall", "action_recall", "action_precision", "object_recall",
    "object_precision", "glcs", "glcs_recall", "glcs_precision", "lcs", "lcs_recall",
    "lcs_precision", "log_length_ratio", "counterfactual",
)
#: Features that see what an unfinished plan breaks (:func:`unfinished_features`): the share
#: of the objects the goal names that the plan touches, the share of the reference's placing
#: steps (verb, object, target categories, counted) the plan also executes, of its last
#: placing steps, and of all the reference's grounded steps (counted, in any order).
UNFINISHED_FEATURES = ("goal_object_recall", "ref_place_recall", "ref_last_place_recall",
                       "ref_step_recall")
#: The goal-state features again, with both plans read the way a person reads them
#: (``evaluate.simulator.reading: faithful``, a second simulator pass; the strict pass above
#: stays the ``goal`` column).
FAITHFUL_FEATURES = ("faithful_goal", "faithful_goal_progress", "faithful_achieved_recall",
                     "faithful_placement_recall")
#: What kind of precondition the plan's failing steps fail (:func:`failure_features`), each
#: as a share of the plan's steps, and the same share beyond the reference's (the
#: references' smallest): a person reading a plan forgives a walk left out more readily than
#: a container never opened, and a failure the reference shares is the simulator's.
FAILURE_KINDS = {
    "reach": ("obj_reachable", "target_reachable", "tool_reachable"),
    "closed": ("obj_not_in_closed", "target_open"),
    "held": ("obj_held", "hand_free"),
    "affordance": ("obj_movable", "obj_openable", "obj_toggleable", "target_not_obj",
                   "clean_tool", "slice_tool"),
}
FAILURE_FEATURES = tuple(f"{k}_failures" for k in FAILURE_KINDS) + tuple(
    f"{k}_failures_excess" for k in FAILURE_KINDS)
#: Every feature :func:`judge_features` computes; the committed judge reads a subset.
#: REFERENCE_FEATURES: the final state and steps against the references
#: (:mod:`gala_core.evaluation.reference`).
ALL_FEATURES = (FEATURES + UNFINISHED_FEATURES + FAITHFUL_FEATURES + REFERENCE_FEATURES
                + FAILURE_FEATURES)
#: How many of the reference's last placing steps ``ref_last_place_recall`` looks at.
LAST_PLACINGS = 3
_UNGROUNDED = ("unknown object", "unknown target", "unknown verb", "not an action", "no object")


def _touched(trace: Iterable[dict], objects: Mapping[str, str]
             ) -> tuple[set[tuple[str, str]], set[str]]:
    """(verb, category) of every executed step's object, and every category it grounded.

    Categories, not instances: two correct plans often pick different cookies.
    """
    actions: set[tuple[str, str]] = set()
    cats: set[str] = set()
    for rec in trace:
        args = rec.get("args") or []
        for k, arg in enumerate(args):
            for inst in [arg.get("instance")] + list(arg.get("group", [])):
                if inst:
                    cat = objects.get(inst, inst)
                    cats.add(cat)
                    if k == 0 and rec.get("ok"):
                        actions.add((rec.get("verb", ""), cat))
    return actions, cats


def _failure_shares(trace: Sequence[dict]) -> dict[str, float]:
    """Per :data:`FAILURE_KINDS` kind, the share of the trace's steps whose failed check is
    of that kind."""
    n = len(trace)
    return {kind: _share(sum(1 for rec in trace if rec.get("check") in checks), n, 0.0)
            for kind, checks in FAILURE_KINDS.items()}


def failure_features(plan_result, refs: Sequence) -> dict[str, float]:
    """:data:`FAILURE_FEATURES` of a plan against its references' results (None entries
    skipped; no reference: the excess is the plan's own share)."""
    plan = _failure_shares(plan_result.trace)
    ref_shares = [_failure_shares(r.trace) for r in refs if r is not None]
    out = {f"{k}_failures": v for k, v in plan.items()}
    for k, v in plan.items():
        floor = min((r[k] for r in ref_shares), default=0.0)
        out[f"{k}_failures_excess"] = max(0.0, v - floor)
    return out


def grounded_steps(trace: Iterable[dict], objects: Mapping[str, str]) -> list[tuple]:
    """Each step as (canonical verb, category of each grounded argument): the plan with its
    wording removed (``basket1`` / ``basket_1`` / ``basket.n.01_1`` read alike)."""
    out = []
    for rec in trace:
        cats = tuple(objects.get(a.get("instance") or "", a.get("instance") or
                                 str(a.get("arg", "")).lower()) for a in rec.get("args") or [])
        out.append((rec.get("verb", ""), cats))
    return out


def grounded_lcs(a: list[tuple], b: list[tuple]) -> int:
    """LCS length of two grounded step sequences (exact equality)."""
    import numpy as np

    from gala_core.evaluation.lcs import lcs_length

    if not a or not b:
        return 0
    ids: dict[tuple, int] = {}
    ia = np.array([ids.setdefault(x, len(ids)) for x in a])
    ib = np.array([ids.setdefault(x, len(ids)) for x in b])
    return lcs_length(ia[:, None] == ib[None, :])


def _placings(trace: Iterable[dict], objects: Mapping[str, str]) -> list[tuple]:
    """(verb, object category, target category) of every executed placing step, in order."""
    out = []
    for rec in trace:
        verb = rec.get("verb", "")
        if rec.get("ok") and verb.startswith("place"):
            cats = tuple(objects.get(a.get("instance") or "", a.get("instance") or "")
                         for a in (rec.get("args") or [])[:2])
            out.append((verb, *cats))
    return out


def unfinished_features(problem, lits, plan_result, ref_result) -> dict[str, float]:
    """:data:`UNFINISHED_FEATURES` of one plan (cheap: read from the two traces).

    Args:
        problem: the instance's parsed BDDL problem.
        lits: its goal literals (:func:`goal_literals`).
        plan_result: the plan's simulation result.
        ref_result: the reference's simulation result, or None (the reference-relative
            features are then 0).
    """
    _, plan_cats = _touched(plan_result.trace, problem.objects)
    goal_cats = {problem.objects[a] for atom, _ in lits for a in atom.args
                 if a in problem.objects and not problem.objects[a].startswith(("floor", "agent"))}
    out = {"goal_object_recall": _share(len(goal_cats & plan_cats), len(goal_cats)),
           "ref_place_recall": 0.0, "ref_last_place_recall": 0.0, "ref_step_recall": 0.0}
    if ref_result is None:
        return out
    # multisets: a plan that puts one of two cups in the box has done half of it
    plan_places = Counter(_placings(plan_result.trace, problem.objects))
    ref_places = _placings(ref_result.trace, problem.objects)
    out["ref_place_recall"] = _multiset_recall(plan_places, ref_places)
    out["ref_last_place_recall"] = _multiset_recall(plan_places, ref_places[-LAST_PLACINGS:])
    out["ref_step_recall"] = _multiset_recall(
        Counter(grounded_steps(plan_result.trace, problem.objects)),
        grounded_steps(ref_result.trace, problem.objects))
    return out


def _multiset_recall(plan: Counter, ref: Sequence[tuple]) -> float:
    """Share of ``ref``'s items (with multiplicity) that ``plan`` also holds; 1 when empty."""
    return _share(sum((Counter(ref) & plan).values()), len(ref))


def _share(part: float, whole: float, empty: float = 1.0) -> float:
    return part / whole if whole else empty


def _truth(holds, atom: Atom) -> bool:
    try:
        return bool(holds(atom))
    except Exception:  # an odd atom (a room as argument): false, never a crash
        return False


def _state_features(problem, lits, init_ok, parts, plan_result, ref_result) -> dict[str, float]:
    """Goal-state comparison of one plan with its reference (one simulator setting)."""
    from gala_core.evaluation.goals import goal_progress

    plan_holds = plan_result.final_state.holds
    plan_ok = [_truth(plan_holds, a) == w for a, w in lits]
    out = {"goal_progress": goal_progress(problem.goal, problem.objects, plan_holds),
           "ref_goal_progress": 0.0, "achieved_recall": 0.0, "rel_progress": 0.0,
           "placement_recall": 0.0, "ref_achieved_none": 1.0, "ref_places": 0.0}
    if ref_result is None:
        return out
    ref_holds = ref_result.final_state.holds
    ref_ok = [_truth(ref_holds, a) == w for a, w in lits]
    achieved = [i for i in range(len(lits)) if ref_ok[i] and not init_ok[i]]
    placed = [i for i in achieved if lits[i][0].predicate in PLACEMENT_PREDICATES and lits[i][1]]
    out["ref_goal_progress"] = goal_progress(problem.goal, problem.objects, ref_holds)
    out["achieved_recall"] = _share(sum(plan_ok[i] for i in achieved), len(achieved))
    out["ref_achieved_none"] = float(not achieved)
    out["ref_places"] = float(bool(placed))
    out["placement_recall"] = _share(sum(plan_ok[i] for i in placed), len(placed))
    # conjunct by conjunct, graded (quantifiers make it blind to which cookie went where)
    num = den = 0.0
    for c in parts:
        r = goal_progress(c, problem.objects, ref_holds)
        if r > 0:
            num += min(1.0, goal_progress(c, problem.objects, plan_holds) / r)
            den += 1.0
    out["rel_progress"] = _share(num, den)
    return out


def judge_features(problem, plan_result, ref_result, *, lcs: float | None, n_plan: int,
                   n_ref: int, variant: str, faithful: tuple | None = None,
                   task: str | None = None, more_refs: Sequence = ()) -> dict[str, float]:
    """The judge's inputs (:data:`ALL_FEATURES`) for one plan.

    ``plan_result`` / ``ref_result``: the plan's and its reference's simulation results.
    ``ref_result`` may be None (no reference plan): the reference-relative features then
    take their neutral values and ``ref_achieved_none`` is 1.
    ``faithful``: (plan result, reference result) under the faithful reading, for
    :data:`FAITHFUL_FEATURES`; None: the results above are read again (they are faithful
    already, or no second pass was run).
    ``task``: the task text; ``more_refs``: other references' results (another gold style),
    beside ``ref_result``, for :data:`REFERENCE_FEATURES`.
    """
    from gala_core.evaluation.simulator import WorldState

    init = WorldState.from_problem(problem)
    lits = goal_literals(problem.goal, problem.objects)
    init_ok = [_truth(init.holds, a) == w for a, w in lits]
    f = _state_features(problem, lits, init_ok, conjuncts(problem.goal), plan_result,
                        ref_result)
    n_exec = len(plan_result.executable)
    first = plan_result.first_failure
    ungrounded = sum(1 for rec in plan_result.trace
                     if not rec.get("ok") and str(rec.get("reason", "")).startswith(_UNGROUNDED))
    f.update({
        "exec": sum(plan_result.executable) / n_exec if n_exec else 0.0,
        "fully_exec": float(n_exec > 0 and all(plan_result.executable)),
        "first_failure_at": (first[0] / n_exec) if first and n_exec else 1.0,
        "ungrounded_share": _share(ungrounded, n_exec, 0.0),
        "goal": float(plan_result.goal_satisfied),
        "counterfactual": float(variant == "counterfactual"),
        "lcs": float(lcs) if lcs is not None else 0.0,
        "log_length_ratio": math.log((n_plan + 1) / (n_ref + 1)),
    })
    if lcs is not None and n_plan and n_ref:
        length = lcs * max(n_plan, n_ref)
        f["lcs_recall"], f["lcs_precision"] = length / n_ref, length / n_plan
    else:
        f["lcs_recall"] = f["lcs_precision"] = 0.0
    plan_actions, plan_cats = _touched(plan_result.trace, problem.objects)
    if ref_result is not None:
        ref_actions, ref_cats = _touched(ref_result.trace, problem.objects)
        common = len(plan_actions & ref_actions)
        f["action_recall"] = _share(common, len(ref_actions), 0.0)
        f["action_precision"] = _share(common, len(plan_actions), 0.0)
        f["object_recall"] = _share(len(plan_cats & ref_cats), len(ref_cats), 0.0)
        f["object_precision"] = _share(len(plan_cats & ref_cats), len(plan_cats), 0.0)
        gp, gr = (grounded_steps(plan_result.trace, problem.objects),
                  grounded_steps(ref_result.trace, problem.objects))
        g = grounded_lcs(gp, gr)
        f["glcs"] = _share(g, max(len(gp), len(gr)), 0.0)
        f["glcs_recall"], f["glcs_precision"] = _share(g, len(gr), 0.0), _share(g, len(gp), 0.0)
    else:
        for k in ("action_recall", "action_precision", "object_recall", "object_precision",
                  "glcs", "glcs_recall", "glcs_precision"):
            f[k] = 0.0
    f.update(unfinished_features(problem, lits, plan_result, ref_result))
    f_plan, f_ref = faithful if faithful is not None else (plan_result, ref_result)
    ff = _state_features(problem, lits, init_ok, conjuncts(problem.goal), f_plan, f_ref)
    f.update({"faithful_goal": float(f_plan.goal_satisfied),
              "faithful_goal_progress": ff["goal_progress"],
              "faithful_achieved_recall": ff["achieved_recall"],
              "faithful_placement_recall": ff["placement_recall"]})
    f.update(reference_features(problem, lits, plan_result, [ref_result, *more_refs], task))
    f.update(failure_features(plan_result, [ref_result, *more_refs]))
    return {k: float(f[k]) for k in ALL_FEATURES}


def _safe_eval(ev, formula: Formula) -> bool:
    try:
        return ev.evaluate(formula)
    except Exception:
        return False


def matches_reference(features: Mapping[str, float]) -> bool:
    """The reference-relative rule: the plan executes (Exec >= 0.95) and its final state
    satisfies every goal literal the reference achieved and every goal conjunct the reference
    satisfies, as far as the reference got. A reference that achieved nothing proves nothing:
    the rule then does not apply."""
    return (features["exec"] >= 0.95 and features["ref_achieved_none"] == 0.0
            and features["achieved_recall"] >= 1.0 - 1e-9
            and features["rel_progress"] >= 1.0 - 1e-9)


def never_places(features: Mapping[str, float]) -> bool:
    """The veto: the reference puts goal objects where the goal wants them, the plan puts
    none of them there."""
    return features["ref_places"] == 1.0 and features["placement_recall"] == 0.0


# ----------------------------------------------------------------------------------- judge


@dataclass(frozen=True)
class Judge:
    """A fitted logistic-regression judge: ``p = sigmoid(b + w . (x - mean) / scale)``
    (the verdict also applies the rule and the veto, see :func:`verdict`)."""

    features: tuple[str, ...]
    mean: tuple[float, ...]
    scale: tuple[float, ...]
    coef: tuple[float, ...]
    intercept: float
    threshold: float
    meta: dict

    def probability(self, x: Mapping[str, float]) -> float:
        z = self.intercept + sum(w * (x[k] - m) / s for k, m, s, w in
                                 zip(self.features, self.mean, self.scale, self.coef))
        return 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, z))))

    def to_json(self) -> dict:
        return {"kind": "logistic_regression", "features": list(self.features),
                "mean": list(self.mean), "scale": list(self.scale), "coef": list(self.coef),
                "intercept": self.intercept, "threshold": self.threshold, "meta": self.meta}

    @classmethod
    def from_json(cls, data: dict, path: str | Path = "<judge>") -> "Judge":
        try:
            feats = tuple(data["features"])
            unknown = sorted(set(feats) - set(ALL_FEATURES))
            if unknown:
                raise ConfigError(f"judge uses unknown features {unknown}; known: "
                                  f"{list(ALL_FEATURES)}", path=path)
            j = cls(feats, tuple(map(float, data["mean"])), tuple(map(float, data["scale"])),
                    tuple(map(float, data["coef"])), float(data["intercept"]),
                    float(data["threshold"]), dict(data.get("meta", {})))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"not a judge file ({type(exc).__name__}: {exc}); regenerate it "
                              "with `dvc repro fit-judge`", path=path) from None
        if not (len(j.features) == len(j.mean) == len(j.scale) == len(j.coef)):
            raise ConfigError("judge file: features, mean, scale and coef differ in length",
                              path=path)
        return j


def load_judge(path: str | Path | None = None) -> Judge:
    """The fitted judge from ``path`` (default: the committed :data:`DEFAULT_MODEL`)."""
    path = Path(path) if path else DEFAULT_MODEL
    if not path.is_file():
        raise ConfigError("judge file not found (evaluate.judge_model; the default ships with "
                          "the package, regenerate it with `dvc repro fit-judge`)", path=path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"unreadable judge file: {exc}", path=path) from None
    return Judge.from_json(data, path)


def verdict(kind: str, features: Mapping[str, float], judge: Judge | None
            ) -> tuple[float, float | None]:
    """(corr, score) of one plan under the judge ``kind`` (see :data:`JUDGES`)."""
    if kind == "goal":
        return features["goal"], None
    if kind == "relative_goal":
        ok = (matches_reference(features) or features["goal"] == 1.0) and not never_places(
            features)
        return float(ok), features["achieved_recall"]
    if kind != "learned" or judge is None:
        raise ConfigError(f"evaluate.judge must be one of {', '.join(JUDGES)}, got {kind!r}",
                          path="params.yaml")
    p = judge.probability(features)
    ok = (p >= judge.threshold or matches_reference(features)) and not never_places(features)
    return float(ok), round(p, 6)
