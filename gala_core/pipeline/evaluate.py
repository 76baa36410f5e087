"""Stage evaluate: samples.parquet + plans -> metrics, Table 1, agreement."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json, write_table
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary


def evaluate(params: dict[str, Any], samples_path: str | Path, out_dir: str | Path,
             progress: bool = True, predictions_dir: str | Path | None = None,
             part_out: str | Path | None = None, headline_out: str | Path | None = None,
             stage_metrics: dict[str, str | Path] | None = None) -> dict:
    """Score every plan set of ``evaluate.plans``; Table 1, metrics and agreement under out_dir.

    Corr is the verdict of ``evaluate.judge`` (the fitted judge of ``evaluate.judge_model``,
    by default the committed ``gala_core/resources/corr_judge.json``); Goal the strict check.
    Writes ``metrics.json`` ({source: {all|normal|counterfactual|splits: ...}}),
    ``samples/<source>.parquet`` (per-sample scores and traces), ``table1.md``,
    ``agreement.json`` / ``agreement.md`` and ``agreement_pairs.csv`` (for ``dvc plots``).
    ``part_out``: this benchmark's Table 1 cells for the ``report`` stage; ``headline_out``: the
    few numbers ``dvc metrics show`` prints, with the semantics AUROC and the room probe read
    from ``stage_metrics`` (``{"counterfactual": path, "tricl": path}``) where given.
    """
    from gala_core.data.io import write_text
    from gala_core.evaluation import metrics as ev
    from gala_core.evaluation import reports as rep
    from gala_core.evaluation.table1 import headline, joint_table

    cfg = section(params, "evaluate")
    bench, executor, cfg = benchmark_scoring(params, cfg)
    sources = _plan_sources(cfg)
    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    rows, metrics, lines = ev.run_sources(samples, list(sources), cfg, progress=progress,
                                          executor=executor)
    out_dir = Path(out_dir)
    names = {src: ev.source_key(src) for src in sources}
    for src, src_rows in rows.items():
        write_table(src_rows, out_dir / "samples" / f"{names[src]}.parquet", schema.EVAL_SAMPLES)
    keyed = {names[src]: m for src, m in metrics.items()}
    write_json(keyed, out_dir / "metrics.json")
    planner_metrics: dict = {}
    if predictions_dir is not None and Path(predictions_dir).is_dir():
        planner_metrics, planner_lines = _score_planner(samples, predictions_dir, cfg, bench,
                                                        executor, out_dir, progress)
        lines.extend(planner_lines)
    part = _table1_part(params, bench, keyed, planner_metrics)
    write_text(joint_table([part], splits=("val", "test", "train"), with_paper=False)[0],
               out_dir / "table1.md")
    if part_out:
        write_json(part, part_out)
    failures_text, failures = "", {}
    if bench.gold_failures is not None:  # an own executor lists its own gold failures
        if "gold" in rows:
            failures_text, counts, line = _own_gold_failures(bench, samples, rows["gold"])
            failures[bench.name] = counts
            lines.append(line)
        # agreement with people and the BDDL gold report are about BDDL-simulated plans
        samples, rows = [], {src: [] for src in rows}
    report = rep.write_agreement(out_dir, samples, rows, require(cfg, "agreement_fit_split", str, "evaluate"))
    if headline_out:
        write_json(headline(part, _headline_extra(report, stage_metrics or {})), headline_out)
    write_text(rep.agreement_pairs_csv(samples, rows, report["lcs_threshold_t"]),
               out_dir / "agreement_pairs.csv")
    lines.append(_write_verb_coverage(samples, out_dir))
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


def _plan_sources(cfg: dict[str, Any]) -> list[str]:
    """``evaluate.plans`` as a list of plan sources (one string is a list of one)."""
    sources = cfg.get("plans")
    if isinstance(sources, str):
        sources = [sources]
    if not sources or not all(isinstance(s, str) for s in sources):
        raise ConfigError("evaluate.plans must be a list of plan sources", path="params.yaml")
    return sources


def _score_planner(samples: list[dict], predictions_dir: str | Path, cfg: dict[str, Any], bench,
                   executor, out_dir: Path, progress: bool) -> tuple[dict, list[str]]:
    """Score the planner's predictions: write ``samples/<key>.<split>.parquet`` and
    ``planner.json``; return (planner metrics, summary lines), with the benchmark's
    failure causes where it has them."""
    from gala_core.embeddings import shared_embedder
    from gala_core.evaluation import planner_rows

    scored: dict = {}
    planner_metrics, titled, planner_lines = planner_rows.score_predictions(
        samples, predictions_dir, cfg, embedder=shared_embedder(), progress=progress,
        executor=executor, scored=scored)
    for (key, split), (plans, pred_rows) in scored.items():
        write_table(pred_rows, out_dir / "samples" / f"{key}.{split}.parquet",
                    schema.EVAL_SAMPLES)
        if bench.failure_causes is not None:  # why the planner's plans miss the goal
            causes = bench.failure_causes(samples, plans, pred_rows)
            planner_metrics[key][split]["failure_causes"] = causes
            planner_lines.append(f"{key}.{split} misses the goal: " + (", ".join(
                f"{c} {n}" for c, n in list(causes.items())[:5]) or "never"))
    write_json(planner_metrics, out_dir / "planner.json")
    return planner_metrics, planner_lines


def _own_gold_failures(bench, samples: list[dict], gold_rows: list[dict]) -> tuple[str, dict, str]:
    """(report section, counts per split, summary line) of the gold plans that fail under the
    benchmark's own executor."""
    text, counts = bench.gold_failures(samples, gold_rows)
    failures_text = f"## {bench.title} gold plans that fail\n\n" + text
    line = f"{bench.name} gold: " + ", ".join(
        f"{sp} exec {c['exec']:.4f} goal {c['goal']:.4f} ({c['goal_failed']}/"
        f"{c['plans']} fail the goal)" for sp, c in counts.items())
    return failures_text, counts, line


def _write_verb_coverage(samples: list[dict], out_dir: Path) -> str:
    """Write ``verb_coverage.json`` (how much of the gold steps the verb table knows); return
    its summary line."""
    from gala_core.data.plans import verb_coverage

    coverage = verb_coverage([s[col] for s in samples for col in ("gold_1", "gold_2") if s[col]])
    write_json(coverage, out_dir / "verb_coverage.json")
    return (f"verb table covers {coverage['occurrence_share']:.2%} of the "
            f"{coverage['steps']} gold steps and {coverage['known_distinct']}/"
            f"{coverage['distinct_verbs']} distinct verbs; unknown: "
            + ", ".join(f"{v or '<no call>'} x{c}" for v, c in coverage["unknown"].items()))


def benchmark_scoring(params: dict[str, Any], cfg: dict[str, Any]):
    """(benchmark, its own executor or None, the evaluate section it is scored with).

    A benchmark with its own executor (ALFRED) scores Exec / Goal / Corr itself, configured by
    ``benchmarks.<name>.executor``; one whose Corr is its exact goal check (``corr: goal``)
    gets the goal as its verdict instead of the learned judge.
    """
    from functools import partial

    from gala_core.benchmarks import registry

    name = require(section(params, "dataset"), "name", str, "dataset")
    bench = registry.get(name)
    executor = None
    if bench.score_sample is not None:
        executor_cfg = section(params, "dataset").get("executor") or {}
        executor = partial(_own_executor, bench.score_sample, executor_cfg)
    elif bench.corr == "goal":
        cfg = {**cfg, "judge": "goal"}
    return bench, executor, cfg


def _own_executor(score_sample, executor_cfg, sample, plan):
    return score_sample(sample, plan, executor_cfg)


def _table1_part(params, bench, source_metrics, planner_metrics) -> dict:
    """This benchmark's Table 1 cells (what the ``report`` stage joins)."""
    from gala_core.evaluation.table1 import benchmark_part

    backend = require(section(params, "finetune"), "backend", str, "finetune")
    return benchmark_part(bench.name, bench.title, bench.corr, bench.variants, source_metrics,
                          planner_metrics, backend)


def _headline_extra(agreement: dict | None, stage_metrics: dict[str, str | Path]) -> dict:
    """The judge's agreement with people and the Step 1-2 evidence on val, for the headline.

    The judge's agreement is val's alone: the judge was fitted on train's labels, so a figure
    pooled over both splits would read partly in-sample.
    """
    from gala_core.data.io import read_json

    extra: dict[str, Any] = {}
    val_block = (agreement or {}).get("split_val") or {}
    if val_block.get("n"):
        extra["judge_val"] = {"mcc": val_block["corr"]["mcc"],
                              "auroc": val_block["corr"]["auroc"], "n": val_block["n"]}
    for kind, path in stage_metrics.items():
        data = read_json(path)
        val = data.get("val") or {}
        if kind == "counterfactual" and "object" in val:
            extra["counterfactual_auroc_val"] = val["object"].get("auroc")
        elif kind == "tricl" and "val" in (data.get("probe") or {}):
            probe = data["probe"]["val"]
            extra["room_probe_val"] = {"tricl": probe.get("tricl"), "text": probe.get("text")}
        elif kind == "area_label" and "accuracy" in val:
            extra["area_accuracy_val"] = val["accuracy"]
            if "object_accuracy" in val:  # each object under its area, as G_k shows it
                extra["area_object_accuracy_val"] = val["object_accuracy"]
    return extra
