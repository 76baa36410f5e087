"""Stage render: objects + hyperedges (+ areas, attribute scores) -> data/render/*.png, index.html.

Besides the evenly spread pictures it draws ``figure.png``: one sample picked by a rule
(:func:`figure_sample`, ``render.figure_split`` / ``render.figure_seed``), the README's
picture, so that no one chooses it by looking.
"""

from __future__ import annotations

import random
import re
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import atomic_path, read_table, write_text
from gala_core.errors import ConfigError
from gala_core.pipeline.common import summary


def pick_samples(sample_ids: list[str], limit: int) -> list[str]:
    """At most ``limit`` ids, evenly spread over the sorted list (deterministic)."""
    ids = sorted(sample_ids)
    if limit >= len(ids):
        return ids
    step = len(ids) / limit
    return [ids[int(i * step)] for i in range(limit)]


def figure_sample(samples: list[dict], split: str, seed: int) -> str | None:
    """The figure's sample: drawn with ``random.Random(seed)`` from the sorted ids of
    ``split``'s counterfactual instances (the twist shows), or of all its instances when it
    has none; None when the split is empty."""
    in_split = [s for s in samples if s["split"] == split]
    pool = [s for s in in_split if s["variant"] == "counterfactual"] or in_split
    ids = sorted(s["sample_id"] for s in pool)
    return random.Random(seed).choice(ids) if ids else None


def render(params: dict[str, Any], samples_path: str | Path, objects_path: str | Path,
           hyperedges_path: str | Path, out_dir: str | Path, *,
           areas_path: str | Path | None = None,
           attribute_scores_path: str | Path | None = None, progress: bool = True) -> dict:
    from gala_core.scene.render import draw_sample, index_html

    cfg = section(params, "render")
    limit = require(cfg, "max_samples", int, "render")
    threshold = require(cfg, "cf_threshold", float, "render")
    dpi = require(cfg, "dpi", int, "render")
    figure_split = require(cfg, "figure_split", str, "render")
    figure_seed = require(cfg, "figure_seed", int, "render")
    if limit < 1 or dpi < 20:
        raise ConfigError("render.max_samples must be >= 1 and render.dpi >= 20",
                          path="params.yaml")
    root = Path(require(section(params, "dataset"), "root", str, "dataset"))

    samples = {s["sample_id"]: s for s in read_table(samples_path, schema.SAMPLES).to_pylist()}
    objects = _by_sample(read_table(objects_path, schema.OBJECTS).to_pylist())
    edges = _by_sample(read_table(hyperedges_path, schema.HYPEREDGES).to_pylist())
    area_of = _area_labels(areas_path)
    flags, top = _score_flags(attribute_scores_path, threshold)
    twists = _twists(root, samples)
    chosen = pick_samples([sid for sid in objects if sid in samples], limit)
    figure = figure_sample([samples[sid] for sid in objects if sid in samples], figure_split,
                           figure_seed)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in out_dir.glob("*.png"):  # a smaller max_samples must not leave old pictures
        stale.unlink()
    entries, problems = [], []
    for i, sid in enumerate(tqdm(chosen, desc="render", unit="sample", disable=not progress)):
        s = samples[sid]
        view = _sample_view(root, s, objects[sid], edges.get(sid, []), area_of, flags, top,
                            twists.get(sid, ""))
        name = f"{i:03d}_{re.sub(r'[^A-Za-z0-9_.-]+', '__', sid)}.png"
        try:
            with atomic_path(out_dir / name) as tmp:
                draw_sample(view, tmp, dpi=dpi)
        except OSError as exc:  # an unreadable frame: record it, go on with the rest
            problems.append(f"{sid}: {exc}")
            continue
        entries.append({"file": name, "sample_id": sid, "variant": s["variant"],
                        "split": s["split"], "task": s["task"].split("\n")[0],
                        "areas": sorted(set(view.area_of.values())), "twist": view.twist,
                        "flags": sorted({f"{o} {a}" for o, fl in view.flags.items()
                                         for a, _ in fl})})
    if figure is not None:
        view = _sample_view(root, samples[figure], objects[figure], edges.get(figure, []),
                            area_of, flags, top, twists.get(figure, ""))
        try:
            with atomic_path(out_dir / "figure.png") as tmp:
                draw_sample(view, tmp, dpi=dpi)
        except OSError as exc:
            problems.append(f"{figure}: {exc}")
            figure = None
    write_text(index_html(entries), out_dir / "index.html")
    stats = {"rendered": len(entries), "samples": len(objects), "problems": problems,
             "with_frame": sum(1 for sid in chosen if samples[sid]["frames"]),
             "figure": figure,
             "area_labels": areas_path is not None,
             "counterfactual_scores": attribute_scores_path is not None}
    summary("render", f"{len(entries)} of {len(objects)} samples drawn to {out_dir}/ "
                      f"(index.html; {stats['with_frame']} with a frame; area labels "
                      f"{'from ' + str(areas_path) if areas_path else 'not given'}; "
                      f"counterfactual flags "
                      f"{'r >= ' + str(threshold) if attribute_scores_path else 'not given'}; "
                      f"{len(problems)} problems; figure.png: {figure or 'none'})")
    return stats


def _by_sample(rows: list[dict]) -> dict[str, list[dict]]:
    """Rows grouped by ``sample_id``, in their order."""
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["sample_id"], []).append(r)
    return out


def _area_labels(areas_path: str | Path | None) -> dict[str, str]:
    """hyperedge_id -> its area label (unlabelled hyperedges left out; none without a file)."""
    area_of: dict[str, str] = {}
    if areas_path is not None:
        for a in read_table(areas_path, schema.AREAS).to_pylist():
            if a["area_label"]:
                area_of[a["hyperedge_id"]] = a["area_label"]
    return area_of


def _score_flags(attribute_scores_path: str | Path | None, threshold: float) -> tuple[
        dict[tuple[str, str], list[tuple[str, float]]], dict[str, tuple[str, str, float]]]:
    """(sample, object) -> its (attribute, r) with r >= threshold; and per sample its
    highest-scored (object, attribute, r), relations aside."""
    flags: dict[tuple[str, str], list[tuple[str, float]]] = {}
    top: dict[str, tuple[str, str, float]] = {}  # sample -> (object, attribute, r), relations aside
    if attribute_scores_path is not None:
        for s in read_table(attribute_scores_path, schema.ATTRIBUTE_SCORES).to_pylist():
            if s["r"] is not None and " " not in s["attribute"].removeprefix("not ") and (
                    s["sample_id"] not in top or s["r"] > top[s["sample_id"]][2]):
                top[s["sample_id"]] = (s["object_id"], s["attribute"], s["r"])
            if s["r"] is not None and s["r"] >= threshold:
                flags.setdefault((s["sample_id"], s["object_id"]), []).append(
                    (s["attribute"], s["r"]))
    return flags, top


def _twists(root: Path, samples: dict[str, dict]) -> dict[str, str]:
    """What each counterfactual changes, where the benchmark knows."""
    from gala_core.benchmarks import registry

    twists: dict[str, str] = {}
    for name, group in registry.of_samples(list(samples.values())).items():
        if registry.get(name).twists is not None:
            twists.update(registry.get(name).twists(root, [s["sample_id"] for s in group]))
    return twists


def _sample_view(root: Path, s: dict, objects: list[dict], edges: list[dict],
                 area_of: dict[str, str], flags: dict[tuple[str, str], list[tuple[str, float]]],
                 top: dict[str, tuple[str, str, float]], twist: str):
    """The sample's :class:`SampleView`: its first frame on disk, areas, flags, top score."""
    from gala_core.scene.render import SampleView

    sid = s["sample_id"]
    frame = None
    for rel in s["frames"]:
        if (root / rel).is_file():
            frame = root / rel
            break
    view = SampleView(sid, s["variant"], s["split"], s["task"], objects, edges,
                      {e["hyperedge_id"]: area_of[e["hyperedge_id"]]
                       for e in edges if e["hyperedge_id"] in area_of},
                      {o["object_id"]: flags[(sid, o["object_id"])] for o in objects
                       if (sid, o["object_id"]) in flags}, frame, twist)
    if sid in top:
        label = next((o["label"] for o in objects if o["object_id"] == top[sid][0]),
                     top[sid][0])
        view.top_score = (label, top[sid][1], top[sid][2])
    return view
