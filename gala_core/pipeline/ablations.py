"""``gala ablations``: the paper's Table 2 as a grid of DVC experiments, and its report.

``queue`` stages one experiment per (row, seed) with ``dvc exp run --queue`` (each row's
settings and the seed as ``-S`` overrides, :mod:`gala_core.evaluation.ablations`), named
``<prefix>-<row>-s<seed>``; a cell whose experiment already exists or is queued is skipped, so
an interrupted grid resumes. ``run`` first reproduces the grid's base in the workspace
(``dvc repro`` at the composed params), queues the cells with the workspace's uncached outputs
(``-C``; it refuses a tree that differs from HEAD beyond the pipeline's own outputs, naming
the files, so every experiment's code is that commit's), runs the queue one experiment at a time (``dvc exp run --run-all -j 1``, each in its
own temporary copy of the workspace, where every stage whose deps and params a row does not
touch is up to date: dropping L_g reruns TriCL and what follows it, never detect or cluster)
and writes the report. ``report`` reads the finished
experiments of the current commit (``dvc exp show --json``), each one's per-instance scores
(``data/<benchmark>/eval/samples/planner*.<split>.parquet``, through ``dvc.api`` at the
experiment's revision) and its predictions' hash (its ``dvc.lock``), and writes
``table2.{md,json}``, ``table2_diffs.csv`` (the plot's data) and ``table2.png``.
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gala_core.data.io import write_json, write_text
from gala_core.errors import GalaError
from gala_core.evaluation.ablations import (
    INTERVAL,
    METRICS,
    PAPER_BENCHMARK,
    ROW_KEYS,
    ROWS,
    ROWS_BY_KEY,
    SEED_KEYS,
    Run,
    benchmark_table,
    diff_rows,
    markdown,
    row_of,
    seed_of,
    seed_overrides,
)
from gala_core.pipeline.common import summary

DEFAULT_PREFIX = "abl"
DECODINGS = {"greedy": "planner", "verified": "planner_verified"}  # eval/samples file stems
# params that may differ between the experiments of one table: the row and the seed
GRID_KEYS = (*ROW_KEYS, *SEED_KEYS)


@dataclass(frozen=True)
class GridCell:
    row: str
    seed: int
    name: str
    overrides: tuple[str, ...]


def grid(rows: Sequence[str], seeds: Sequence[int], prefix: str = DEFAULT_PREFIX,
         extra: Sequence[str] = ()) -> list[GridCell]:
    """One cell per (row, seed), rows in the paper's order; ``extra`` overrides go to every
    cell (``benchmark=[actplan1k,alfred]``, test sizes, ...)."""
    unknown = [r for r in rows if r not in ROWS_BY_KEY]
    if unknown:
        raise GalaError(f"unknown Table 2 row(s) {', '.join(unknown)}; rows are "
                        f"{', '.join(ROWS_BY_KEY)}")
    if not seeds or len(set(seeds)) != len(seeds):
        raise GalaError(f"seeds must be distinct and at least one, got {list(seeds)}")
    ordered = [r for r in ROWS if r.key in rows]
    return [GridCell(r.key, int(s), f"{prefix}-{r.key}-s{int(s)}",
                     (*r.overrides(), *seed_overrides(s), *extra))
            for r in ordered for s in seeds]


def _dvc(args: Sequence[str], cwd: Path, capture: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "dvc", *args], cwd=cwd, text=True,
                          capture_output=capture)
    if proc.returncode != 0:
        detail = (proc.stderr or proc.stdout or "").strip()[-2000:] if capture else ""
        raise GalaError(f"`dvc {' '.join(args)}` failed ({proc.returncode}): {detail}",
                        path=cwd)
    return proc


def experiments(cwd: Path) -> list[dict[str, Any]]:
    """The experiments of the current commit: ``{"name", "rev", "state", "params"}`` each
    (``state``: ``success`` | ``queued`` | ``running`` | ``failed``; ``params``: its
    params.yaml, empty until it ran)."""
    shown = json.loads(_dvc(["exp", "show", "--json"], cwd).stdout or "[]")
    out = []
    for baseline in shown:
        for exp in baseline.get("experiments") or []:
            for rev in exp.get("revs") or []:
                data = rev.get("data") or {}
                params = ((data.get("params") or {}).get("params.yaml") or {}).get("data") or {}
                state = (exp.get("executor") or {}).get("state") or ("failed" if rev.get("error")
                                                                     else "success")
                out.append({"name": rev.get("name") or exp.get("name"), "rev": rev.get("rev"),
                            "state": state, "params": params,
                            "timestamp": data.get("timestamp"),
                            "metrics": data.get("metrics") or {}})
    return out


def reproduce_base(cwd: Path, extra: Sequence[str] = ()) -> None:
    """The grid's shared upstream, in the workspace: ``params.yaml`` composed from ``conf/``
    with the ``extra`` overrides (as every queued ``dvc exp run -S`` composes it), then ``dvc
    repro``. Every experiment starts from this workspace, so a stage whose deps and params a
    row does not change is up to date there, uncached outputs (the stages' summary JSONs)
    included, and is not rerun."""
    from gala_core.params import compose, write_params

    composed = compose(cwd / "conf", list(extra))
    path = cwd / "params.yaml"
    if not path.is_file() or yaml.safe_load(path.read_text()) != composed:
        write_params(composed, path)
        print(f"[ablations] params.yaml recomposed from conf/"
              f"{' with ' + ' '.join(extra) if extra else ''}", flush=True)
    _dvc(["repro"], cwd, capture=False)


def workspace_outputs(cwd: Path) -> list[str]:
    """Untracked, not ignored paths under data/ (and dvc.lock, before its first commit): the
    uncached outputs of the workspace's stages and their lock, which a queued experiment (a
    fresh checkout of the tracked files) would not have otherwise. DVC's copy (``-C``) copies a
    file only into a folder the checkout has, so a file under a folder without tracked files
    travels as its shallowest such folder."""
    def git_files(*args: str) -> list[str]:
        proc = subprocess.run(["git", "ls-files", "-z", *args], cwd=cwd, capture_output=True,
                              text=True)
        return [p for p in proc.stdout.split("\0") if p]

    checked_out = {str(parent) for f in git_files() for parent in Path(f).parents}
    paths = set()
    for rel in git_files("--others", "--exclude-standard", "data", "dvc.lock"):
        parts = Path(rel).parts
        missing = next((Path(*parts[:i]) for i in range(1, len(parts))
                        if str(Path(*parts[:i])) not in checked_out), None)
        paths.add(str(missing) if missing else rel)
    return sorted(paths)


def queue(cells: Sequence[GridCell], cwd: Path) -> list[str]:
    """Queue the cells not yet run or queued, each with the workspace's uncached outputs
    (``-C``); returns the names queued.

    Raises:
        GalaError: naming the dirty files when the tree differs from HEAD beyond what the
            pipeline writes itself (``provenance.DERIVED``): a queued experiment snapshots the
            workspace, and Table 2 must name the commit its code is.
    """
    from gala_core.provenance import require_clean

    require_clean(cwd, "a Table 2 grid")
    known = experiments(cwd)
    have = {e["name"] for e in known if e["state"] != "failed"}
    failed = sorted({e["name"] for e in known if e["state"] == "failed"}
                    & {c.name for c in cells} - have)
    if failed:  # a failed cell is queued again under its name
        _dvc(["queue", "remove", *failed], cwd)
    copied = [a for path in workspace_outputs(cwd) for a in ("-C", path)]
    queued = []
    for cell in cells:
        if cell.name in have:
            continue
        args = ["exp", "run", "--queue", "-n", cell.name, *copied]
        for override in cell.overrides:
            args += ["-S", override]
        _dvc(args, cwd)
        queued.append(cell.name)
    return queued


def run_queue(cwd: Path, jobs: int = 1) -> None:
    """Run every queued experiment, ``jobs`` at a time, and wait for them (DVC prints each
    stage's progress)."""
    _dvc(["exp", "run", "--run-all", "-j", str(jobs)], cwd, capture=False)


def _grid_fingerprint(params: dict[str, Any]) -> str:
    """The params of an experiment with its row and seed keys blanked: experiments of one
    table must agree on everything else."""
    blanked = json.loads(json.dumps(params))
    for key in GRID_KEYS:
        *parents, name = key.split(".")  # finetune.joint.enabled: three levels
        path = [blanked]
        for part in parents:
            path.append(path[-1].get(part) if isinstance(path[-1], dict) else None)
        if isinstance(path[-1], dict):
            path[-1].pop(name, None)
            # a section left empty is as absent (finetune.joint holds more than the row's key)
            for part, parent, node in reversed(list(zip(parents, path[:-1], path[1:]))):
                if node == {}:
                    parent.pop(part)
    return json.dumps(blanked, sort_keys=True)


def _read_parquet_at(cwd: Path, path: str, rev: str) -> list[dict[str, Any]] | None:
    import dvc.api
    import pyarrow.parquet as pq
    from dvc.exceptions import PathMissingError

    try:
        with dvc.api.open(path, repo=str(cwd), rev=rev, mode="rb") as handle:
            return pq.read_table(io.BytesIO(handle.read())).to_pylist()
    except (FileNotFoundError, PathMissingError):  # that split or decoding was not scored
        return None


def _lock_at(cwd: Path, rev: str) -> dict[str, Any]:
    """The experiment's dvc.lock (empty when it has none)."""
    proc = subprocess.run(["git", "show", f"{rev}:dvc.lock"], cwd=cwd, capture_output=True,
                          text=True)
    return (yaml.safe_load(proc.stdout) or {}) if proc.returncode == 0 else {}


# what an experiment's dvc.lock says of the artifacts between TriCL and the plans
ARTIFACTS = {"knowledge": ("tricl-encode", "tricl/knowledge.parquet"),
             "sft": ("sft-build", "sft"), "model": ("finetune", "finetune/model"),
             "predictions": ("predict", "predictions")}


def _out_hash(lock: dict[str, Any], benchmark: str, artifact: str) -> str | None:
    """md5 of one of :data:`ARTIFACTS` of ``benchmark`` in an experiment's dvc.lock."""
    stage_name, path = ARTIFACTS[artifact]
    stage = (lock.get("stages") or {}).get(f"{stage_name}@{benchmark}") or {}
    return next((o.get("md5") for o in stage.get("outs") or []
                 if o.get("path") == f"data/{benchmark}/{path}"), None)


def knowledge_rows(by_exp: dict[str, dict], rows_seeds: dict[str, tuple[str, int]],
                   split: str) -> list[dict]:
    """Per Table 2 row (in ROWS order), G_k's refinement over its seeds: nodes moved, areas
    merged, and the object-level area accuracy before and after refinement on the fit split
    (out of fold) and on ``split`` (tricl-encode's ``knowledge`` metrics), means over seeds."""
    out = []
    for row in ROWS:
        blocks = [k for name, k in sorted(by_exp.items()) if rows_seeds.get(name, ("",))[0]
                  == row.key]
        if not blocks:
            continue

        def mean(values):
            values = [v for v in values if v is not None]
            return round(float(np.mean(values)), 4) if values else None

        ref = [b.get("refinement") or {} for b in blocks]
        out.append({"row": row.key, "title": row.title, "seeds": len(blocks),
                    "moved": mean([b["moved"] for b in blocks]),
                    "merged": mean([b["merged"] for b in blocks]),
                    "fit_before": mean([r.get("fit", {}).get("before") for r in ref]),
                    "fit_after_oof": mean([r.get("fit", {}).get("after_oof") for r in ref]),
                    "before": mean([r.get(split, {}).get("before") for r in ref]),
                    "after": mean([r.get(split, {}).get("after") for r in ref])})
    return out


def knowledge_markdown(title: str, rows: list[dict], split: str) -> str:
    lines = [f"### {title}", "", f"Object-level area-label accuracy against the benchmark's "
             f"membership truth, before -> after refinement (train: out of fold by activity; "
             f"{split}: the rule chosen on train), and the refinement's nodes moved and areas "
             "merged; means over seeds.", "",
             f"| Row | Seeds | Moved | Merged | Train before | Train after (OOF) | {split} before "
             f"| {split} after |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['title']} | {r['seeds']} | {r['moved']} | {r['merged']} | "
                     f"{r['fit_before']} | {r['fit_after_oof']} | {r['before']} | "
                     f"{r['after']} |")
    return "\n".join(lines)


def same_as_gala(artifacts: dict[str, dict[str, dict[str, str | None]]],
                 rows_seeds: dict[str, tuple[str, int]], benchmark: str) -> dict[str, list[str]]:
    """Per artifact, the experiments whose artifact is GaLa's at the same seed: a row whose
    planner (``model``) is GaLa's cannot differ from it in Table 2 but by decoding noise."""
    gala = {seed: name for name, (row, seed) in rows_seeds.items() if row == "gala"}
    out: dict[str, list[str]] = {a: [] for a in ARTIFACTS}
    for name, (row, seed) in sorted(rows_seeds.items()):
        if row == "gala" or seed not in gala:
            continue
        mine = artifacts.get(name, {}).get(benchmark, {})
        theirs = artifacts.get(gala[seed], {}).get(benchmark, {})
        for artifact in ARTIFACTS:
            if mine.get(artifact) is not None and mine.get(artifact) == theirs.get(artifact):
                out[artifact].append(name)
    return out


@dataclass
class Collected:
    """What :func:`collect_runs` found: ``runs[benchmark][decoding]``, the notes on what was
    left out, each experiment's predictions hash per benchmark, and the planner backend."""

    runs: dict[str, dict[str, list[Run]]]
    notes: list[str]
    hashes: dict[str, dict[str, str | None]]
    backend: str | None
    finished: dict[str, str | None]  # experiment -> its commit time (when it finished)
    artifacts: dict[str, dict[str, dict[str, str | None]]]  # exp -> benchmark -> ARTIFACTS md5
    rows_seeds: dict[str, tuple[str, int]]  # exp -> (row key, seed)
    knowledge: dict[str, dict[str, dict]]  # benchmark -> exp -> its tricl.json "knowledge"


def collect_runs(cwd: Path, prefix: str, split: str) -> Collected:
    """Every finished grid experiment's per-instance scores.

    Returns:
        a :class:`Collected`; an experiment outside the grid (no Table 2 row, no shared seed)
        or without scores is left out with a note.

    Raises:
        GalaError: when the experiments disagree on a setting other than the row and seed
            (their differences would not be the ablation's alone).
    """
    runs: dict[str, dict[str, list[Run]]] = {}
    notes: list[str] = []
    fingerprints: dict[str, list[str]] = {}
    hashes: dict[str, dict[str, str | None]] = {}
    artifacts: dict[str, dict[str, dict[str, str | None]]] = {}
    rows_seeds: dict[str, tuple[str, int]] = {}
    knowledge: dict[str, dict[str, dict]] = {}
    finished: dict[str, str | None] = {}
    backend = None
    for exp in experiments(cwd):
        name = exp["name"] or exp["rev"]
        if not str(name).startswith(f"{prefix}-"):
            continue
        if exp["state"] != "success":
            notes.append(f"{name}: {exp['state']}, left out")
            continue
        row, seed = row_of(exp["params"]), seed_of(exp["params"])
        if row is None or seed is None:
            notes.append(f"{name}: not a Table 2 row with one seed (sft.knowledge, tricl.losses, "
                         f"{', '.join(SEED_KEYS)}), left out")
            continue
        fingerprints.setdefault(_grid_fingerprint(exp["params"]), []).append(name)
        backend = (exp["params"].get("finetune") or {}).get("backend")
        finished[name] = exp.get("timestamp")
        lock = _lock_at(cwd, exp["rev"])
        for benchmark in exp["params"].get("benchmarks") or {}:
            headline = ((exp["metrics"].get(f"data/{benchmark}/metrics/headline.json") or {})
                        .get("data") or {})
            probe = headline.get("room_probe_val")
            tricl = ((exp["metrics"].get(f"data/{benchmark}/metrics/tricl.json") or {})
                     .get("data") or {})
            if tricl.get("knowledge"):
                knowledge.setdefault(benchmark, {})[name] = tricl["knowledge"]
            artifacts.setdefault(name, {})[benchmark] = {
                a: _out_hash(lock, benchmark, a) for a in ARTIFACTS}
            hashes.setdefault(name, {})[benchmark] = artifacts[name][benchmark]["predictions"]
            rows_seeds[name] = (row.key, seed)
            for decoding, stem in DECODINGS.items():
                rows = _read_parquet_at(
                    cwd, f"data/{benchmark}/eval/samples/{stem}.{split}.parquet", exp["rev"])
                if rows is None:
                    notes.append(f"{name}: no {decoding} scores on {benchmark} {split}")
                    continue
                scores = {r["sample_id"]: {k: r[k] for k in ("variant", "exec", "lcs", "corr")}
                          for r in rows if r.get("excluded") is None}
                runs.setdefault(benchmark, {}).setdefault(decoding, []).append(
                    Run(row.key, seed, name, scores, probe))
    if len(fingerprints) > 1:
        groups = "; ".join(", ".join(sorted(names)) for names in fingerprints.values())
        raise GalaError(f"the {prefix}-* experiments differ in settings other than the row and "
                        f"the seed ({groups}); give each grid its own --prefix")
    return Collected(runs, notes, hashes, backend, finished, artifacts, rows_seeds, knowledge)


def _plot(diffs: list[dict], out: Path) -> None:
    """Each row's difference from GaLa with its interval, one panel per benchmark and metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    greedy = [d for d in diffs if d["decoding"] == "greedy"]
    panels = sorted({(d["benchmark"], d["metric"]) for d in greedy},
                    key=lambda p: (p[0], METRICS.index(p[1])))
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 2.8), squeeze=False)
    for ax, (benchmark, metric) in zip(axes[0], panels):
        cells = [d for d in greedy if d["benchmark"] == benchmark and d["metric"] == metric]
        labels = [f"{d['row']} ({d['variant'][:2]})" for d in cells]
        y = range(len(cells))
        ax.errorbar([d["diff"] for d in cells], y, fmt="o", color="tab:blue",
                    xerr=[[d["diff"] - d["low"] for d in cells],
                          [d["high"] - d["diff"] for d in cells]], capsize=3)
        ax.axvline(0, color="grey", lw=0.8)
        ax.set_yticks(list(y), labels, fontsize=7)
        ax.set_title(f"{benchmark}: {metric} vs GaLa", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def report(cwd: str | Path = ".", out_dir: str | Path = "data/report",
           prefix: str = DEFAULT_PREFIX, split: str = "val", n_boot: int = 10_000,
           provenance: dict[str, Any] | None = None) -> dict[str, Any]:
    """Table 2 from the finished ``<prefix>-*`` experiments -> ``out_dir/table2.{md,json}``.

    Each benchmark's title and variants are the registry's.

    Args:
        provenance: extra keys for the JSON (git revision, params hash, wall time).
    """
    from gala_core.benchmarks import registry

    cwd, out_dir = Path(cwd), Path(out_dir)
    found = collect_runs(cwd, prefix, split)
    runs, notes = found.runs, found.notes
    if not runs:
        raise GalaError(f"no finished {prefix}-* experiment with scores on {split}; run "
                        "`gala ablations run` (or queue and run them: `gala ablations queue`, "
                        "`dvc exp run --run-all`)", path=cwd)
    tables, sections, diffs = {}, [], []
    for benchmark in sorted(runs):
        spec = registry.get(benchmark)
        title = spec.title
        shown = ["counterfactual", "normal"] if spec.variants else ["all"]
        tables[benchmark] = {"title": title, "split": split, "variants": shown}
        for decoding, decoding_runs in runs[benchmark].items():
            try:
                rows = benchmark_table(decoding_runs, shown, n_boot=n_boot,
                                       with_paper=benchmark == PAPER_BENCHMARK)
            except ValueError as err:  # an ambiguous grid: name it, write nothing
                raise GalaError(f"{benchmark}: {err}", path=cwd) from None
            tables[benchmark][decoding] = rows
            sections.append(markdown(f"{title}, {split}, {found.backend} planner ({decoding})", rows,
                                     shown, with_probe=decoding == "greedy"))
            diffs += diff_rows(benchmark, decoding, rows)
        gk = knowledge_rows(found.knowledge.get(benchmark, {}), found.rows_seeds, split)
        tables[benchmark]["knowledge"] = gk
        if gk:
            sections.append(knowledge_markdown(f"{title}: G_k per row", gk, split))
        same = same_as_gala(found.artifacts, found.rows_seeds, benchmark)
        tables[benchmark]["same_as_gala"] = same
        sections.append(f"{title}: experiments whose planner is GaLa's at the same seed: "
                        f"{', '.join(same['model']) or 'none'}; whose SFT records (the "
                        f"planner's input) are GaLa's: {', '.join(same['sft']) or 'none'}.")
    baseline = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                              text=True).stdout.strip() or None
    data = {"split": split, "n_boot": n_boot, "interval": INTERVAL,
            # the commit the experiments were queued from (each one's code and conf/): the
            # grid refuses to queue from a dirty tree
            "experiments_baseline": baseline,
            "backend": found.backend, "benchmarks": tables, "predictions_md5": found.hashes,
            "artifacts_md5": found.artifacts,
            "finished": found.finished, "notes": notes,
            **(provenance or {})}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(data, out_dir / "table2.json")
    write_text("# Table 2: ablations\n\nMean over seeds; in brackets each row's difference from "
               "GaLa with its 95 % interval (two-level paired bootstrap: seeds and instances "
               "resampled; per-seed differences in table2.json). "
               "Exec and Corr in %, LCS in [0, 1].\n\n" + "\n\n".join(sections) + "\n"
               + ("\nNotes: " + "; ".join(notes) + "\n" if notes else ""),
               out_dir / "table2.md")
    with open(out_dir / "table2_diffs.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=["benchmark", "decoding", "variant",
                                                    "metric", "row", "diff", "low", "high", "n"])
        writer.writeheader()
        writer.writerows(diffs)
    _plot(diffs, out_dir / "table2.png")
    summary("ablations", f"Table 2 over {', '.join(sorted(runs))}: "
                         f"{sum(len(t.get('greedy', [])) for t in tables.values())} rows -> "
                         f"{out_dir}/table2.md" + (f"; {len(notes)} note(s)" if notes else ""))
    return data


def run_grid(cwd: str | Path, rows: Sequence[str], seeds: Sequence[int],
             extra: Sequence[str] = (), prefix: str = DEFAULT_PREFIX, jobs: int = 1,
             out_dir: str | Path = "data/report", split: str = "val",
             n_boot: int = 10_000) -> dict[str, Any]:
    """Reproduce the grid's base in the workspace, queue the grid, run it, write Table 2; the
    JSON records the wall time."""
    from gala_core.provenance import require_clean

    cwd = Path(cwd)
    t0 = time.perf_counter()
    cells = grid(rows, seeds, prefix, extra)
    require_clean(cwd, "a Table 2 grid")  # before the base's repro, which takes minutes
    reproduce_base(cwd, extra)
    queued = queue(cells, cwd)
    print(f"[ablations] {len(cells)} cells, {len(queued)} queued "
          f"({len(cells) - len(queued)} already run)", flush=True)
    if queued:
        run_queue(cwd, jobs)
    return report(cwd, out_dir, prefix, split, n_boot,
                  provenance={"grid_wall_s": round(time.perf_counter() - t0, 1),
                              "cells": [c.name for c in cells]})
