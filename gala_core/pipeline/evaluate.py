"""Stage evaluate: samples.parquet + plans -> metrics, Table 1, agreement."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gala_core.config import section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json, write_table
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary


def evaluate(params: dict[str, Any], samples_path: str | Path, out_dir: str | Path,
             progress: bool = True, predictions_dir: str | Path | None = None) -> dict:
    """Score every plan set of ``evaluate.plans``; Table 1, metrics and agreement under out_dir.

    Corr is the verdict of ``evaluate.judge`` (the fitted judge of ``evaluate.judge_model``,
    by default the committed ``gala_core/resources/corr_judge.json``); Goal the strict check.
    Writes ``metrics.json`` ({source: {all|normal|counterfactual|splits: ...}}),
    ``samples/<source>.parquet`` (per-sample scores and traces), ``table1.md``,
    ``agreement.json`` / ``agreement.md`` and ``agreement_pairs.csv`` (for ``dvc plots``).
    """
    from gala_core.data.io import write_text
    from gala_core.evaluation import metrics as ev
    from gala_core.evaluation import reports as rep

    cfg = section(params, "evaluate")
    sources = cfg.get("plans")
    if isinstance(sources, str):
        sources = [sources]
    if not sources or not all(isinstance(s, str) for s in sources):
        raise ConfigError("evaluate.plans must be a list of plan sources", path="params.yaml")
    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    rows, metrics, lines = ev.run_sources(samples, list(sources), cfg, progress=progress)
    out_dir = Path(out_dir)
    names = {src: ev.source_key(src) for src in sources}
    for src, src_rows in rows.items():
        write_table(src_rows, out_dir / "samples" / f"{names[src]}.parquet", schema.EVAL_SAMPLES)
    keyed = {names[src]: m for src, m in metrics.items()}
    write_json(keyed, out_dir / "metrics.json")
    table = ev.table1_with_splits(keyed)
    if predictions_dir is not None and Path(predictions_dir).is_dir():
        from gala_core.embeddings import shared_embedder
        from gala_core.evaluation import planner_rows

        scored: dict = {}
        planner_metrics, titled, planner_lines = planner_rows.score_predictions(
            samples, predictions_dir, cfg, embedder=shared_embedder(), progress=progress,
            scored=scored)
        for (key, split), (plans, pred_rows) in scored.items():
            write_table(pred_rows, out_dir / "samples" / f"{key}.{split}.parquet",
                        schema.EVAL_SAMPLES)
            if any(s.get("dataset") == "alfred" for s in samples):  # registry: failure_causes
                from gala_core.benchmarks.alfred.planner import failure_causes

                causes = failure_causes(samples, plans, pred_rows)
                planner_metrics[key][split]["failure_causes"] = causes
                planner_lines.append(f"{key}.{split} misses the goal: " + (", ".join(
                    f"{c} {n}" for c, n in list(causes.items())[:5]) or "never"))
        write_json(planner_metrics, out_dir / "planner.json")
        table += planner_rows.planner_table(keyed, titled)
        lines.extend(planner_lines)
    write_text(table, out_dir / "table1.md")
    from gala_core.benchmarks.alfred import executor as alfred

    alfred_samples = [s for s in samples if s.get("dataset") == "alfred"]
    failures_text, failures = "", {}
    if alfred_samples:  # ALFRED's columns beside ActPlan-1K's, its own gold-failure list
        ids = alfred.alfred_ids(alfred_samples)
        write_text(alfred.table1_both({names[src]: r for src, r in rows.items()}, samples,
                                      ev.SOURCE_TITLES), out_dir / "table1.md")
        if "gold" in rows:
            text, counts = alfred.gold_failures(
                alfred_samples, [r for r in rows["gold"] if r["sample_id"] in ids])
            failures_text, failures["alfred"] = "## ALFRED gold plans that fail\n\n" + text, counts
            lines.append("alfred gold: " + ", ".join(
                f"{sp} exec {c['exec']:.4f} goal {c['goal']:.4f} ({c['goal_failed']}/"
                f"{c['plans']} fail the goal)" for sp, c in counts.items()))
        samples = [s for s in samples if s["sample_id"] not in ids]
        rows = {src: [r for r in src_rows if r["sample_id"] not in ids]
                for src, src_rows in rows.items()}
    report = rep.write_agreement(out_dir, samples, rows, cfg.get("agreement_fit_split", "train"))
    write_text(rep.agreement_pairs_csv(samples, rows, report["lcs_threshold_t"]),
               out_dir / "agreement_pairs.csv")
    from gala_core.data.plans import verb_coverage

    coverage = verb_coverage([s[col] for s in samples for col in ("gold_1", "gold_2") if s[col]])
    write_json(coverage, out_dir / "verb_coverage.json")
    lines.append(f"verb table covers {coverage['occurrence_share']:.2%} of the "
                 f"{coverage['steps']} gold steps and {coverage['known_distinct']}/"
                 f"{coverage['distinct_verbs']} distinct verbs; unknown: "
                 + ", ".join(f"{v or '<no call>'} x{c}" for v, c in coverage["unknown"].items()))
    if samples and any(src in rows for src in ("gold", "gold_2")):
        text, counts = rep.gold_failure_report(samples, rows)
        failures_text = text + ("\n" + failures_text if failures_text else "")
        failures.update(counts)
        for src, c in counts.items():
            lines.append(f"{src}: {c['failing']}/{c['plans']} gold plans fail; causes "
                         + ", ".join(f"{k} {v}" for k, v in list(c["causes"].items())[:4]))
    if failures:
        write_text(failures_text, out_dir / "gold_failures.md")
        write_json(failures, out_dir / "gold_failures.json")
    for line in lines:
        summary("evaluate", line)
    summary("evaluate", rep.agreement_summary(report))
    return keyed
