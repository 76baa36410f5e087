"""Scoring plans: Executability, LCS, Correctness and the strict goal check per sample.

- **Exec** = executable steps / steps, from the symbolic simulator (:mod:`gala_core.evaluation.simulator`)
  run on the instance's BDDL ``:init``; an empty plan scores 0.
- **Corr** = the judge's verdict (:mod:`gala_core.evaluation.judge`, ``evaluate.judge``): by
  default a logistic regression fitted on the train split's human labels over the plan's and
  its reference's simulation, with a reference-relative goal rule and a placement veto.
- **Goal** = 1 when the BDDL ``:goal`` holds in the simulator's final state, else 0 (the
  strict check, Corr before the judge).
- **LCS** = ActPlan-1K's definition (:mod:`gala_core.evaluation.lcs`) against the reference gold
  plan; it needs no BDDL, so instances with malformed BDDL get it too.

Convention (ActPlan-1K): GPT-4V plans are scored against ``gold_1`` (jsonl ``gold_gpt`` /
``plan_gold_1.txt``), Gemini plans against ``gold_2`` (``gold_gemini`` / ``plan_gold_2.txt``);
a predictions file against ``evaluate.reference``.

Instances with malformed BDDL, or without a plan from the chosen source, are listed with the
reason (``excluded``) and left out of the Exec / Corr / Goal means (malformed-BDDL instances
still count in the LCS mean, ``n_lcs``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core.data.bddl import parse_problem
from gala_core.data.io import read_table
from gala_core.data.plans import bound_steps, split_steps
from gala_core.data.sources import SHIPPED_SOURCES
from gala_core.errors import BddlError, ConfigError, GalaError

VARIANTS = ("normal", "counterfactual")
#: The gold-vs-gold check: each gold style scored against the other style's reference.
#: Both were written as correct solutions, so a judge that trusts its reference too literally
#: (wording, step order) shows here.
CROSS_GOLD = {"gold_2_vs_1": ("gold_2", "gold_1"), "gold_1_vs_2": ("gold_1", "gold_2")}
#: The gold styles every ActPlan-1K instance ships (``plan_gold_1.txt`` / ``plan_gold_2.txt``).
GOLD_COLUMNS = ("gold_1", "gold_2")
CROSS_GOLD_TITLES = {"gold_2_vs_1": "Gold style 2 vs style-1 reference",
                     "gold_1_vs_2": "Gold style 1 vs style-2 reference"}


# ------------------------------------------------------------------------------------ config


def simulator_config(cfg: dict[str, Any]):
    """``evaluate.simulator`` (+ ``evaluate.grounding_threshold``) -> SimConfig, checked."""
    from gala_core.evaluation.simulator import sim_config_from

    return sim_config_from(cfg)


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
            plans[sample_id] = bound_steps(plan)
        else:
            notes.append(f"{where}: 'plan' must be a string or a list of strings; skipped")

    if path.suffix == ".parquet":
        table = read_table(path)
        if not {"sample_id", "plan"} <= set(table.column_names):
            raise GalaError("predictions need columns 'sample_id' and 'plan'", path=path)
        for i, row in enumerate(table.select(["sample_id", "plan"]).to_pylist()):
            add(f"{path}:row {i}", row["sample_id"], row["plan"])
    elif path.suffix in (".jsonl", ".json"):
        for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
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
    if source in SHIPPED_SOURCES or source in CROSS_GOLD:
        plan_col, ref_col = SHIPPED_SOURCES.get(source) or CROSS_GOLD[source]
        plans = {s["sample_id"]: s[plan_col] for s in samples if s[plan_col]}
        notes: list[str] = []
    else:
        if reference not in ("gold_1", "gold_2"):
            raise ConfigError(f"evaluate.reference must be gold_1 or gold_2, got {reference!r}",
                              path="params.yaml")
        if not (source.endswith(".parquet") or source.endswith(".jsonl")):
            raise ConfigError(f"plan source {source!r} is neither one of "
                              f"{', '.join([*SHIPPED_SOURCES, *CROSS_GOLD])} nor a "
                              ".parquet/.jsonl file")
        plans, notes = read_predictions(source)
        ref_col = reference
        known = {s["sample_id"] for s in samples}
        unknown = sorted(set(plans) - known)
        if unknown:
            notes.append(f"{len(unknown)} predictions for unknown sample_ids ignored, e.g. "
                         f"{unknown[0]!r}")
    refs = {s["sample_id"]: s[ref_col] for s in samples}
    return plans, refs, notes


def other_references(samples: list[dict], ref_col: str, plan_col: str | None = None
                     ) -> dict[str, list[list[str]]]:
    """``sample_id -> [gold plan, ...]``: the gold styles beside ``ref_col`` that a sample
    ships (non-empty), for the judge's reference-relative features (``more_refs``).

    ``plan_col``: the column the candidate plans come from (a gold style scored against the
    other, or a synthetic negative made from one); it is never among its own references.
    """
    cols = [c for c in GOLD_COLUMNS if c not in (ref_col, plan_col)]
    return {s["sample_id"]: [list(s[c]) for c in cols if s.get(c)] for s in samples}


def source_references(samples: list[dict], source: str, reference: str = "gold_1"
                      ) -> dict[str, list[list[str]]]:
    """:func:`other_references` of a plan source as :func:`plans_for` reads it: a shipped
    source or a cross-gold pair (the candidate's own column left out), or a predictions file
    scored against ``reference``."""
    if source in SHIPPED_SOURCES or source in CROSS_GOLD:
        plan_col, ref_col = SHIPPED_SOURCES.get(source) or CROSS_GOLD[source]
        return other_references(samples, ref_col, plan_col)
    return other_references(samples, reference)


# ----------------------------------------------------------------------------------- scoring


def _parsed(sample: dict, cache: dict) -> tuple[Any, str | None]:
    """(problem, None) or (None, why) for a sample's BDDL, parsed once per evaluation: the
    cache is ``score_samples``' ``ref_cache``, shared by every plan source."""
    source = sample["bddl_path"] or sample["sample_id"]
    key = ("parsed", source, sample["bddl"])
    if key not in cache:
        try:
            cache[key] = (parse_problem(sample["bddl"], source=source), None)
        except BddlError as exc:
            cache[key] = (None, f"malformed BDDL: {exc}")
    return cache[key]


def score_samples(samples: list[dict], plans: dict[str, list[str]],
                  references: dict[str, list[str]], cfg: dict[str, Any], *, embedder=None,
                  progress: bool = True, desc: str = "evaluate", judge=None,
                  ref_cache: dict | None = None, executor=None,
                  more_references: dict[str, list[list[str]]] | None = None) -> list[dict]:
    """One EVAL_SAMPLES row per sample (excluded ones with their reason).

    ``executor``: ``(sample, plan) -> EVAL_SAMPLES fields`` of a benchmark with its own
    executor and goal check (ALFRED; ``Benchmark.score_sample``); ``None``: the BDDL simulator.
    ``judge``: the fitted :class:`gala_core.evaluation.judge.Judge` for ``evaluate.judge:
    learned`` (default: loaded from ``evaluate.judge_model`` or the shipped file).
    ``ref_cache``: simulations of reference plans, shared between plan sources.
    ``more_references``: ``sample_id -> other reference plans`` (the other gold style,
    :func:`other_references`), simulated like the reference and read by the judge's
    reference-relative features beside it (``judge_features(more_refs=...)``); the fit-judge
    stage and ``evaluate`` pass the same, so the judge sees at scoring time what it was
    fitted on. LCS and the other features read the reference alone.
    LCS needs no BDDL: an instance with malformed BDDL still gets it, Exec / Goal / Corr stay
    null and ``excluded`` says why.
    """
    from gala_core.evaluation.judge import load_judge
    from gala_core.evaluation.lcs import lcs_scores

    sim_cfg = simulator_config(cfg)
    # the judge's FAITHFUL_FEATURES from a second pass under the faithful reading
    # (evaluate.judge_faithful_pass; off: they re-read the first pass, at no cost)
    faithful_cfg = (dataclasses.replace(sim_cfg, reading="faithful")
                    if cfg.get("judge_faithful_pass") and sim_cfg.reading != "faithful"
                    else None)
    lcs_threshold = float(cfg["lcs_threshold"])
    kind = judge_kind(cfg)
    if judge is None and kind == "learned":
        judge = load_judge(cfg.get("judge_model") or None)
    if embedder is None:
        from gala_core.embeddings import shared_embedder

        embedder = shared_embedder()
    ref_cache = {} if ref_cache is None else ref_cache
    rows: list[dict] = []
    lcs_jobs: list[tuple[int, list[str], list[str]]] = []
    pending: list[tuple[int, Any, Any, Any, str, int, int, Any, Any, list]] = []
    for s in tqdm(samples, desc=desc, unit="sample", disable=not progress):
        sid = s["sample_id"]
        row = {"sample_id": sid, "split": s["split"], "scene": s["scene"],
               "activity": s["activity"], "variant": s["variant"], "n_steps": 0, "exec": None,
               "lcs": None, "goal": None, "corr": None, "judge_score": None,
               "first_failure_step": None, "first_failure_reason": None, "unknown_verbs": [],
               "unsatisfied": [], "goal_progress": None, "judge_features": None,
               "trace": "[]", "excluded": None}
        plan = plans.get(sid)
        # bounded before anything (parser, executor regexes, LCS embeddings) sees it; a cut
        # is a recorded, failing step (gala_core.data.plans.bound_steps)
        plan = bound_steps(plan) if plan is not None else None
        ref = references.get(sid) or []
        if executor is not None:  # the benchmark's own executor scores Exec, Goal and Corr
            row.update(executor(s, plan))
            if row["excluded"] is None and ref:
                lcs_jobs.append((len(rows), plan, ref))
        elif plan is None:
            row["excluded"] = "no plan for this sample"
        else:
            row["n_steps"] = len(plan)
            if ref:
                lcs_jobs.append((len(rows), plan, ref))
            problem = None
            if not s["bddl_ok"]:
                row["excluded"] = "; ".join(s["problems"]) or "malformed BDDL"
            else:
                problem, row["excluded"] = _parsed(s, ref_cache)
                if problem is not None and problem.goal_problem:
                    # reported, not repaired into a goal that an absent object makes unreachable
                    row["excluded"], problem = problem.goal_problem, None
            if problem is not None:
                result = _simulate(problem, plan, sim_cfg, embedder)
                row.update(_simulation_row(problem, plan, result))
                ref_result = None
                if ref:
                    key = (sid, tuple(ref))
                    if key not in ref_cache:
                        ref_cache[key] = _simulate(problem, ref, sim_cfg, embedder)
                    ref_result = ref_cache[key]
                more = []
                for other in (more_references or {}).get(sid) or []:
                    o_key = (sid, tuple(other))
                    if o_key not in ref_cache:
                        ref_cache[o_key] = _simulate(problem, other, sim_cfg, embedder)
                    more.append(ref_cache[o_key])
                faithful = None
                if faithful_cfg is not None:
                    f_key = ("faithful", sid, tuple(ref))
                    if ref and f_key not in ref_cache:
                        ref_cache[f_key] = _simulate(problem, ref, faithful_cfg, embedder)
                    faithful = (_simulate(problem, plan, faithful_cfg, embedder),
                                ref_cache.get(f_key))
                pending.append((len(rows), problem, result, ref_result, s["variant"],
                                len(plan), len(ref), faithful, s.get("task"), more))
        rows.append(row)
    if lcs_jobs:
        scores = lcs_scores([(p, r) for _, p, r in lcs_jobs], embedder, threshold=lcs_threshold)
        for (i, _, _), value in zip(lcs_jobs, scores):
            rows[i]["lcs"] = float(value)
    _judge_rows(rows, pending, kind, judge)
    return rows


def judge_kind(cfg: dict[str, Any]) -> str:
    """``evaluate.judge``, checked."""
    from gala_core.evaluation.judge import JUDGES

    kind = cfg["judge"]
    if kind not in JUDGES:
        raise ConfigError(f"evaluate.judge must be one of {', '.join(JUDGES)}, got {kind!r}",
                          path="params.yaml")
    return kind


def _judge_rows(rows: list[dict], pending: list, kind: str, judge) -> None:
    """Features and verdict of every simulated row (LCS is known by now)."""
    from gala_core.evaluation.judge import judge_features, verdict

    for i, problem, result, ref_result, variant, n_plan, n_ref, faithful, task, more in pending:
        row = rows[i]
        feats = judge_features(problem, result, ref_result, lcs=row["lcs"], n_plan=n_plan,
                               n_ref=n_ref, variant=variant, faithful=faithful, task=task,
                               more_refs=more)
        row["corr"], row["judge_score"] = verdict(kind, feats, judge)
        row["judge_features"] = json.dumps({k: round(v, 6) for k, v in feats.items()},
                                           sort_keys=True)


def features_of(row: dict) -> dict[str, float] | None:
    """The judge features stored in an EVAL_SAMPLES row (None when it was not simulated)."""
    text = row.get("judge_features")
    return json.loads(text) if text else None


def _simulate(problem, plan, sim_cfg, embedder):
    from gala_core.evaluation.grounding import Grounder
    from gala_core.evaluation.simulator import simulate

    grounder = Grounder(problem, embedder=embedder, threshold=sim_cfg.grounding_threshold)
    return simulate(problem, plan, grounder=grounder, config=sim_cfg)


def _simulation_row(problem, plan, result) -> dict:
    from gala_core.evaluation.goals import goal_progress

    progress = goal_progress(problem.goal, problem.objects, result.final_state.holds)
    if not plan:
        return {"n_steps": 0, "exec": 0.0, "goal": float(result.goal_satisfied),
                "first_failure_step": None, "first_failure_reason": "empty plan",
                "unknown_verbs": [], "unsatisfied": result.unsatisfied,
                "goal_progress": round(progress, 6), "trace": "[]"}
    unknown = sorted({t["verb"] for t in result.trace if not t.get("known", True) and t["verb"]})
    first = result.first_failure
    return {
        "n_steps": len(result.executable),
        "exec": sum(result.executable) / len(result.executable),
        "goal": float(result.goal_satisfied),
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
    with_lcs = [r for r in rows if r.get("lcs") is not None]
    return {"exec": _mean(r["exec"] for r in scored),
            "lcs": _mean(r["lcs"] for r in with_lcs),
            "corr": _mean(r["corr"] for r in scored),
            "goal": _mean(r.get("goal") for r in scored), "n": len(scored),
            "n_lcs": len(with_lcs)}


def aggregate(rows: list[dict]) -> dict:
    """``{"all"|"normal"|"counterfactual": {exec, lcs, corr, goal, n, n_lcs}, "excluded": n,
    "splits": {split: {...}}}`` (``splits`` only when there are several).

    ``n`` counts the simulated instances (Exec, Corr, Goal); ``n_lcs`` those with an LCS,
    which include instances whose BDDL is malformed."""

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


# ------------------------------------------------------------------------------ entry points


def evaluate_source(samples: list[dict], source: str, cfg: dict[str, Any], *, embedder=None,
                    progress: bool = True, judge=None, ref_cache: dict | None = None,
                    executor=None) -> tuple[list[dict], dict, list[str]]:
    plans, refs, notes = plans_for(samples, source, cfg["reference"])
    rows = score_samples(samples, plans, refs, cfg, embedder=embedder, progress=progress,
                         desc=f"evaluate[{Path(source).name}]", judge=judge,
                         ref_cache=ref_cache, executor=executor,
                         more_references=source_references(samples, source,
                                                           cfg["reference"]))
    return rows, aggregate(rows), notes


def source_key(source: str) -> str:
    """Short name of a plan source for file names and metrics keys."""
    return source if source in SHIPPED_SOURCES or source in CROSS_GOLD else Path(source).stem


def summary_line(source: str, metrics: dict, seconds: float) -> str:
    a, n, c = metrics["all"], metrics["normal"], metrics["counterfactual"]
    return (f"{source}: {a['n']} scored, {metrics['excluded']} excluded; "
            f"exec {_pct(a['exec'])} lcs {_pct(a['lcs'])} corr {_pct(a['corr'])} "
            f"goal {_pct(a['goal'])} (normal corr {_pct(n['corr'])}, counterfactual corr "
            f"{_pct(c['corr'])}); "
            f"{seconds:.1f}s")


def run_sources(samples: list[dict], sources: list[str], cfg: dict[str, Any], *,
                progress: bool = True, executor=None
                ) -> tuple[dict[str, list[dict]], dict[str, dict], list[str]]:
    """Every plan source scored on ``samples`` (one benchmark's; ``executor`` as in
    :func:`score_samples`): (rows by source, metrics by source, summary lines)."""
    from gala_core.embeddings import shared_embedder
    from gala_core.evaluation.judge import load_judge

    embedder = shared_embedder()
    judge = load_judge(cfg.get("judge_model") or None) if judge_kind(cfg) == "learned" else None
    ref_cache: dict = {}
    all_rows, all_metrics, lines = {}, {}, []
    for source in sources:
        t0 = time.perf_counter()
        rows, metrics, notes = evaluate_source(samples, source, cfg, embedder=embedder,
                                               progress=progress, judge=judge,
                                               ref_cache=ref_cache, executor=executor)
        all_rows[source], all_metrics[source] = rows, metrics
        lines.extend(notes)
        lines.append(summary_line(source, metrics, time.perf_counter() - t0))
    return all_rows, all_metrics, lines
