"""Scoring the planner's predictions: per split and variant, DVC metrics and Table 1 rows.

``data/predictions/{split}.parquet`` holds several plan sets per instance, told apart by
``planner`` and ``decoding``; each set is scored with the project's metrics
(:func:`gala_core.evaluation.metrics.score_samples` against ``evaluate.reference``) on the
instances of its split. An empty or unparsable prediction is scored (Exec 0, its steps fail),
never dropped: only instances the evaluation excludes for everyone (malformed BDDL) are left out.

Metrics keys name the row and the split: ``planner.val.counterfactual.corr`` (greedy decoding),
``planner_verified.val.normal.exec`` (best of N by perceived Exec), ``retrieval.val.all.lcs``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gala_core.data.io import read_table

ROW_KEYS = {("retrieval", "nearest_task"): "retrieval"}
ROW_TITLES = {
    "planner": "Planner ({planner}, greedy)",
    "planner_verified": "Planner ({planner}, best of N by perceived Exec)",
    "retrieval": "Retrieval baseline (nearest training task)",
}


def row_key(planner: str, decoding: str) -> str:
    if (planner, decoding) in ROW_KEYS:
        return ROW_KEYS[(planner, decoding)]
    return "planner" if decoding == "greedy" else f"planner_{decoding}"


def prediction_sets(pred_dir: str | Path) -> dict[tuple[str, str], dict]:
    """{(row key, split): {"plans": {sample_id: plan}, "planner": name, "problems": n}}."""
    out: dict[tuple[str, str], dict] = {}
    for path in sorted(Path(pred_dir).glob("*.parquet")):
        split = path.stem
        table = read_table(path)
        if not {"sample_id", "plan", "planner", "decoding"} <= set(table.column_names):
            from gala_core.errors import GalaError

            raise GalaError("predictions need sample_id, plan, planner and decoding; rerun "
                            "`dvc repro predict`", path=path)
        cols = ["sample_id", "plan", "planner", "decoding"] + \
            (["problem"] if "problem" in table.column_names else [])
        for row in table.select(cols).to_pylist():
            key = row_key(row["planner"], row["decoding"])
            entry = out.setdefault((key, split), {"plans": {}, "planner": row["planner"],
                                                  "problems": 0})
            entry["plans"].setdefault(row["sample_id"], list(row["plan"] or []))
            entry["problems"] += bool(row.get("problem"))
    return out


def score_predictions(samples: list[dict], pred_dir: str | Path, cfg: dict[str, Any], *,
                      embedder=None, progress: bool = True, executor=None,
                      scored: dict | None = None
                      ) -> tuple[dict[str, dict], dict[str, dict], list[str]]:
    """(metrics {row: {split: {all|normal|counterfactual: ...}}}, aggregates by title, lines).

    ``executor``: the benchmark's own executor, as in :func:`metrics.score_samples`.
    ``scored``, when given, receives ``{(row, split): (plans by sample_id, EVAL_SAMPLES rows)}``.
    """
    from gala_core.evaluation import metrics as ev

    ref_col = cfg["reference"]
    refs = {s["sample_id"]: s[ref_col] for s in samples}
    more_refs = ev.other_references(samples, ref_col)  # the other gold style, where shipped
    metrics: dict[str, dict] = {}
    titled: dict[str, dict] = {}
    lines: list[str] = []
    ref_cache: dict = {}  # parsed problems and reference simulations, shared by the sets
    for (key, split), entry in prediction_sets(pred_dir).items():
        subset = [s for s in samples if s["split"] == split]
        rows = ev.score_samples(subset, entry["plans"], refs, cfg, embedder=embedder,
                                progress=progress, desc=f"evaluate[{key}.{split}]",
                                executor=executor, ref_cache=ref_cache,
                                more_references=more_refs)
        if scored is not None:
            scored[(key, split)] = (entry["plans"], rows)
        agg = ev.aggregate(rows)
        metrics.setdefault(key, {})[split] = {k: agg[k] for k in ("all", "normal",
                                                                   "counterfactual")}
        metrics[key][split]["excluded"] = agg["excluded"]
        metrics[key][split]["with_problem"] = entry["problems"]
        title = ROW_TITLES.get(key, key).format(planner=entry["planner"])
        titled[f"{title} [{split}]"] = agg
        a = agg["all"]
        lines.append(f"{key}.{split}: {a['n']} scored ({entry['problems']} empty/unparsable/"
                     f"truncated kept), exec {_pct(a['exec'])} lcs {_pct(a['lcs'])} corr "
                     f"{_pct(a['corr'])}")
    return metrics, titled, lines


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f}"
