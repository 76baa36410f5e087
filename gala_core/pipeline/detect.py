"""Stage detect: samples.parquet -> objects.parquet + detect_report.parquet."""

from __future__ import annotations

import collections
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_table
from gala_core.errors import BddlError
from gala_core.pipeline.common import summarise_problems, summary


def detect(params: dict[str, Any], samples_path: str | Path, out: str | Path,
           report_out: str | Path, progress: bool = True) -> dict:
    from gala_core.data.bddl import parse_problem
    from gala_core.scene.detect import check_backend

    cfg = section(params, "detect")
    backend = check_backend(cfg.get("backend"))
    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    problems: dict[str, list[str]] = {s["sample_id"]: [] for s in samples}
    parsed = {}
    from gala_core.benchmarks import registry

    own_scene = {}  # samples of a benchmark with its own scene (no BDDL), e.g. ALFRED's poses
    for name, group in registry.of_samples(samples).items():
        object_rows_of = registry.get(name).object_rows
        if object_rows_of is not None:
            own_scene.update({s["sample_id"]: object_rows_of for s in group})
    for s in samples:
        if s["sample_id"] in own_scene:
            if s["problems"] or not s.get("meta_json"):
                problems[s["sample_id"]].append("excluded: " + "; ".join(s["problems"]))
            continue
        if not s["bddl_ok"]:
            problems[s["sample_id"]].append("excluded: " + "; ".join(s["problems"]))
            continue
        try:
            parsed[s["sample_id"]] = parse_problem(s["bddl"], source=s["bddl_path"] or "?")
        except BddlError as exc:  # samples.parquet edited by hand or an older parser
            problems[s["sample_id"]].append(f"excluded: malformed BDDL: {exc}")

    rows: list[dict] = []
    if backend == "scene_graph":
        from gala_core.scene.detect.scene_graph import object_rows
        from gala_core.scene.layout import LayoutParams

        layout_params = LayoutParams.from_dict(cfg.get("layout") or {})
        for s in tqdm(samples, desc="detect[scene_graph]", unit="sample", disable=not progress):
            if s["sample_id"] in parsed:
                rows.extend(object_rows(s["sample_id"], parsed[s["sample_id"]], layout_params))
            elif s["sample_id"] in own_scene and not problems[s["sample_id"]]:
                rows.extend(own_scene[s["sample_id"]](s))
    else:
        from gala_core.scene.detect.scene_graph import activity_classes
        from gala_core.scene.detect.ultralytics_backend import detect_samples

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
    summary("detect", f"{backend}: {len(rows)} objects in {with_objects}/{len(samples)} samples; "
                       f"{summarise_problems(problems)}")
    return {"objects": len(rows), "samples_with_objects": with_objects}
