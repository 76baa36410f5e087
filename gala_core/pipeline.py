"""The pipeline's stages as functions of (params, input paths, output paths).

``stages/<name>.py`` are thin entry points that DVC calls; the logic lives here so tests reach
it. Each stage reads only the params sections ``dvc.yaml`` declares for it, writes its artifacts
atomically and prints a one-line summary.
"""

from __future__ import annotations

import collections
import logging
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core import schema
from gala_core.config import require, section
from gala_core.errors import BddlError, ConfigError
from gala_core.io import read_table, write_json, write_table

log = logging.getLogger("gala")


def _summary(stage: str, text: str) -> None:
    print(f"[{stage}] {text}", flush=True)


def _summarise_problems(problems_by_sample: dict[str, list[str]], limit: int = 5) -> str:
    bad = {k: v for k, v in problems_by_sample.items() if v}
    if not bad:
        return "no problems"
    first = "; ".join(f"{k}: {v[0]}" for k, v in list(bad.items())[:limit])
    more = f" (+{len(bad) - limit} more)" if len(bad) > limit else ""
    return f"{len(bad)} with problems: {first}{more}"


# ------------------------------------------------------------------------------------- prepare


def prepare(params: dict[str, Any], out: str | Path, summary_out: str | Path | None = None,
            progress: bool = True) -> dict:
    from gala_core.datasets import load_dataset

    cfg = section(params, "dataset")
    name = require(cfg, "name", str, "dataset")
    root = require(cfg, "root", str, "dataset")
    seed = require(cfg, "seed", int, "dataset")
    fractions = cfg.get("fallback_split") or None
    rows, notes = load_dataset(name, root, seed=seed, fallback_fractions=fractions,
                               progress=progress)
    for note in notes:
        log.warning(note)
    write_table(rows, out, schema.SAMPLES)
    counts = {
        "instances": len(rows),
        "split": dict(sorted(collections.Counter(r["split"] for r in rows).items())),
        "variant": dict(sorted(collections.Counter(r["variant"] for r in rows).items())),
        "with_frames": sum(1 for r in rows if r["frames"]),
        "with_problems": sum(1 for r in rows if r["problems"]),
        "with_repairs": sum(1 for r in rows if r["warnings"]),
        "skipped_records": len(notes),
    }
    if summary_out:
        write_json(counts, summary_out)
    split = ", ".join(f"{k} {v}" for k, v in counts["split"].items())
    variant = ", ".join(f"{k} {v}" for k, v in counts["variant"].items())
    _summary("prepare", f"{counts['instances']} instances ({split}; {variant}); "
                        f"{counts['with_frames']} with frames; {counts['with_repairs']} repaired; "
                        f"{_summarise_problems({r['sample_id']: r['problems'] for r in rows})}")
    return counts


# -------------------------------------------------------------------------------------- detect


def detect(params: dict[str, Any], samples_path: str | Path, out: str | Path,
           report_out: str | Path, progress: bool = True) -> dict:
    from gala_core.bddl import parse_problem
    from gala_core.detect import check_backend

    cfg = section(params, "detect")
    backend = check_backend(cfg.get("backend"))
    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    problems: dict[str, list[str]] = {s["sample_id"]: [] for s in samples}
    parsed = {}
    for s in samples:
        if not s["bddl_ok"]:
            problems[s["sample_id"]].append("excluded: " + "; ".join(s["problems"]))
            continue
        try:
            parsed[s["sample_id"]] = parse_problem(s["bddl"], source=s["bddl_path"] or "?")
        except BddlError as exc:  # samples.parquet edited by hand or an older parser
            problems[s["sample_id"]].append(f"excluded: malformed BDDL: {exc}")

    rows: list[dict] = []
    if backend == "scene_graph":
        from gala_core.detect.scene_graph import object_rows
        from gala_core.layout import LayoutParams

        layout_params = LayoutParams.from_dict(cfg.get("layout") or {})
        for s in tqdm(samples, desc="detect[scene_graph]", unit="sample", disable=not progress):
            if s["sample_id"] in parsed:
                rows.extend(object_rows(s["sample_id"], parsed[s["sample_id"]], layout_params))
    else:
        from gala_core.detect.scene_graph import activity_classes
        from gala_core.detect.ultralytics_backend import detect_samples

        root = Path(require(section(params, "dataset"), "root", str, "dataset"))
        inputs = [{"sample_id": s["sample_id"], "frames": [str(root / f) for f in s["frames"]]}
                  for s in samples]
        classes = [activity_classes(parsed[s["sample_id"]]) if s["sample_id"] in parsed else []
                   for s in samples]
        rows, detector_problems = detect_samples(inputs, classes, cfg, progress=progress)
        for sid, reasons in detector_problems.items():
            problems.setdefault(sid, []).extend(reasons)

    write_table(rows, out, schema.OBJECTS)
    per_sample = collections.Counter(r["sample_id"] for r in rows)
    report = [{"sample_id": s["sample_id"], "n_objects": per_sample.get(s["sample_id"], 0),
               "problems": problems[s["sample_id"]]} for s in samples]
    write_table(report, report_out, schema.DETECT_REPORT)
    with_objects = sum(1 for r in report if r["n_objects"])
    _summary("detect", f"{backend}: {len(rows)} objects in {with_objects}/{len(samples)} samples; "
                       f"{_summarise_problems(problems)}")
    return {"objects": len(rows), "samples_with_objects": with_objects}


# ------------------------------------------------------------------------------------- cluster


def cluster(params: dict[str, Any], objects_path: str | Path, hyperedges_out: str | Path,
            incidence_out: str | Path, summary_out: str | Path | None = None,
            progress: bool = True) -> dict:
    from gala_core.hypergraph import ClusterParams, build_hyperedges

    cfg = section(params, "cluster")
    cp = ClusterParams(eps=require(cfg, "eps", float, "cluster"),
                       min_samples=require(cfg, "min_samples", int, "cluster"),
                       noise=require(cfg, "noise", str, "cluster"))
    objects = read_table(objects_path, schema.OBJECTS).to_pylist()
    by_sample: dict[str, list[dict]] = {}
    for obj in objects:
        by_sample.setdefault(obj["sample_id"], []).append(obj)
    edges, incidence = [], []
    for sid in tqdm(sorted(by_sample), desc="cluster", unit="sample", disable=not progress):
        e, inc = build_hyperedges(sid, by_sample[sid], cp)
        edges.extend(e)
        incidence.extend(inc)
    write_table(edges, hyperedges_out, schema.HYPEREDGES)
    write_table(incidence, incidence_out, schema.INCIDENCE)
    n_samples = max(1, len(by_sample))
    stats = {
        "samples": len(by_sample),
        "hyperedges": len(edges),
        "noise_singletons": sum(1 for e in edges if e["is_noise"]),
        "mean_hyperedges_per_sample": round(len(edges) / n_samples, 4),
        "mean_hyperedge_size": round(sum(e["size"] for e in edges) / max(1, len(edges)), 4),
    }
    if summary_out:
        write_json(stats, summary_out)
    _summary("cluster", f"{stats['hyperedges']} hyperedges over {stats['samples']} samples "
                        f"(mean {stats['mean_hyperedges_per_sample']} per sample, mean size "
                        f"{stats['mean_hyperedge_size']}, {stats['noise_singletons']} noise "
                        f"singletons; eps={cp.eps}, min_samples={cp.min_samples}, "
                        f"noise={cp.noise})")
    return stats


# ------------------------------------------------------------------------------------ evaluate


def evaluate(params: dict[str, Any], samples_path: str | Path, out_dir: str | Path,
             progress: bool = True) -> dict:
    """Score every plan set of ``evaluate.plans``; Table 1, metrics and agreement under out_dir.

    Writes ``metrics.json`` ({source: {all|normal|counterfactual|splits: ...}}),
    ``samples/<source>.parquet`` (per-sample scores and traces), ``table1.md``,
    ``agreement.json`` / ``agreement.md`` and ``agreement_pairs.csv`` (for ``dvc plots``).
    """
    from gala_core import evaluation as ev
    from gala_core.io import write_text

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
    text = ev.table1(keyed)
    for split in next(iter(keyed.values())).get("splits", {}):
        text += "\n" + ev.table1(keyed, split)
    write_text(text, out_dir / "table1.md")
    report = ev.agreement(samples, rows, fit_split=cfg.get("agreement_fit_split", "train"))
    write_json(report, out_dir / "agreement.json")
    write_text(ev.agreement_markdown(report), out_dir / "agreement.md")
    write_text(ev.agreement_pairs_csv(samples, rows, report["lcs_threshold_t"]),
               out_dir / "agreement_pairs.csv")
    from gala_core.plans import verb_coverage

    coverage = verb_coverage([s[col] for s in samples for col in ("gold_1", "gold_2") if s[col]])
    write_json(coverage, out_dir / "verb_coverage.json")
    lines.append(f"verb table covers {coverage['occurrence_share']:.2%} of the "
                 f"{coverage['steps']} gold steps and {coverage['known_distinct']}/"
                 f"{coverage['distinct_verbs']} distinct verbs; unknown: "
                 + ", ".join(f"{v or '<no call>'} x{c}" for v, c in coverage["unknown"].items()))
    if any(src in rows for src in ("gold", "gold_2")):
        text, counts = ev.gold_failure_report(samples, rows)
        write_text(text, out_dir / "gold_failures.md")
        write_json(counts, out_dir / "gold_failures.json")
        for src, c in counts.items():
            lines.append(f"{src}: {c['failing']}/{c['plans']} gold plans fail; causes "
                         + ", ".join(f"{k} {v}" for k, v in list(c["causes"].items())[:4]))
    for line in lines:
        _summary("evaluate", line)
    pooled = report["pooled"]["simulator_corr"]
    _summary("evaluate", f"agreement with human labels: simulator Corr MCC {pooled['mcc']:.3f} "
                         f"(n={pooled['n']}), LCS>=t MCC "
                         f"{report['pooled']['lcs_threshold']['mcc']:.3f}")
    return keyed
