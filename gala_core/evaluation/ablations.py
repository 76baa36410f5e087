"""Table 2: the paper's ablations, mean over seeds, each row's difference from GaLa with an interval.

The paper's Table 2 has five rows: GaLa, w/o Hyper (no hypergraph knowledge G_k in the prompt)
and w/o L_n, w/o L_g, w/o L_m (TriCL trained without one of its three losses,
:mod:`gala_core.tricl.losses`). A sixth row is the control: the same pipeline with TriCL's
encoder left at its seeded random initialisation (``tricl.untrained``), so that "TriCL's
training helps" is told apart from "a graph encoder's features help". Each row is a set of
settings, ``sft.knowledge``, ``tricl.losses`` and ``tricl.untrained``, all set explicitly so
that a row means the same whatever the workspace's defaults are; a *run* is one row trained and decoded with one seed (``tricl.seed``,
``finetune.seed`` and ``planner.seed`` together).

A reviewer believes an ablation when the difference is larger than what another seed or
another sample of instances would move it: every row's difference from GaLa gets a 95 %
interval by a two-level paired bootstrap (:func:`two_level_bootstrap_diff`) that resamples the
seeds both rows ran with (seed s of the row with seed s of GaLa) and the instances, so one
lucky or unlucky training run widens the interval instead of being averaged away per instance.
The instance-only interval (seeds pooled per instance, :func:`paired_bootstrap_diff`) and each
seed's own difference stay beside it. Units follow Table 1: Exec and Corr in %, LCS in [0, 1].


The experiments themselves are DVC's (``gala ablations``, :mod:`gala_core.pipeline.ablations`);
this module only turns per-instance scores into the table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gala_core.evaluation.intervals import paired_bootstrap_diff, two_level_bootstrap_diff

METRICS = ("exec", "lcs", "corr")
# what Table 2's intervals are (the results file's ``interval`` field)
INTERVAL = ("95 % two-level paired bootstrap: in each resample the seeds both rows ran with "
            "(seed s of the row with seed s of GaLa) and the instances are drawn with "
            "replacement, independently, so the interval holds the variance between seeds and "
            "between instances (gala_core.evaluation.intervals.two_level_bootstrap_diff); "
            "vs_gala.instance_only: the bootstrap over instances alone, seeds pooled per "
            "instance; vs_gala.per_seed: each seed's own difference")
# Exec and Corr are shown in % (as the paper), LCS as a fraction
PERCENT = {"exec": 100.0, "lcs": 1.0, "corr": 100.0}
SEED_KEYS = ("tricl.seed", "finetune.seed", "planner.seed")
FULL_LOSSES = ("n", "g", "m")


@dataclass(frozen=True)
class AblationRow:
    """One row of Table 2.

    Args:
        key: the row's name in experiment names and the JSON (``gala``, ``no_hyper``, ...).
        title: the paper's name for it.
        knowledge: ``sft.knowledge`` of the row (``refined``: TriCL's G_k; ``none``: the task
            text alone).
        losses: ``tricl.losses`` of the row.
        untrained: ``tricl.untrained`` of the row (True: the control, an untrained encoder).
        paper: the paper's ActPlan-1K figures, ``{variant: (Exec %, LCS, Corr %)}`` (none for
            the control, which the paper does not have).
    """

    key: str
    title: str
    knowledge: str
    losses: tuple[str, ...]
    untrained: bool = False
    joint: bool = False  # finetune.joint.enabled: the planner trained jointly with TriCL
    paper: Mapping[str, tuple[float, float, float]] = field(default_factory=dict)

    def overrides(self) -> list[str]:
        """Hydra overrides (``dvc exp run -S``) that select this row. ``finetune.joint``
        exists for the tiny backend only, so only the joint row names it (off is the default
        every other row runs with)."""
        return [f"sft.knowledge={self.knowledge}", f"tricl.losses=[{','.join(self.losses)}]",
                f"tricl.untrained={str(self.untrained).lower()}"] + (
                    ["finetune.joint.enabled=true"] if self.joint else [])

    def matches(self, params: Mapping[str, Any]) -> bool:
        sft, tricl = params.get("sft") or {}, params.get("tricl") or {}
        joint = ((params.get("finetune") or {}).get("joint") or {}).get("enabled")
        return (sft.get("knowledge") == self.knowledge
                and tuple(tricl.get("losses") or ()) == self.losses
                and _flag(tricl.get("untrained")) == self.untrained
                and _flag(joint) == self.joint)


def _flag(value: Any) -> bool:
    """A boolean param as a ``-S`` override may write it (``"true"``)."""
    return value == "true" if isinstance(value, str) else bool(value)


# The params a row sets (AblationRow.overrides): experiments of one grid differ in these and the
# seed keys alone.
ROW_KEYS = ("sft.knowledge", "tricl.losses", "tricl.untrained", "finetune.joint.enabled")


# The paper's Table 2 (ActPlan-1K, one run each): counterfactual then normal, Exec % / LCS / Corr %.
ROWS: tuple[AblationRow, ...] = (
    AblationRow("gala", "GaLa", "refined", FULL_LOSSES,
                paper={"counterfactual": (55.1, 0.59, 37.2), "normal": (65.8, 0.66, 47.5)}),
    AblationRow("no_hyper", "w/o Hyper", "none", FULL_LOSSES,
                paper={"counterfactual": (51.7, 0.56, 32.2), "normal": (61.5, 0.62, 44.3)}),
    AblationRow("no_ln", "w/o L_n", "refined", ("g", "m"),
                paper={"counterfactual": (52.1, 0.56, 33.6), "normal": (62.3, 0.63, 45.1)}),
    AblationRow("no_lg", "w/o L_g", "refined", ("n", "m"),
                paper={"counterfactual": (52.7, 0.57, 34.0), "normal": (63.2, 0.64, 45.6)}),
    AblationRow("no_lm", "w/o L_m", "refined", ("n", "g"),
                paper={"counterfactual": (52.4, 0.57, 33.9), "normal": (63.5, 0.64, 46.1)}),
    AblationRow("untrained", "Control: untrained TriCL", "refined", FULL_LOSSES,
                untrained=True),
    # GaLa with the planner and TriCL trained together (L_plan + 0.5 L_TriCL, finetune.joint)
    AblationRow("joint", "GaLa (joint)", "refined", FULL_LOSSES, joint=True),
)
ROWS_BY_KEY = {row.key: row for row in ROWS}
PAPER_BENCHMARK = "actplan1k"  # the benchmark the paper's Table 2 reports


def row_of(params: Mapping[str, Any]) -> AblationRow | None:
    """The Table 2 row whose settings ``params`` has, or None."""
    return next((row for row in ROWS if row.matches(params)), None)


def seed_of(params: Mapping[str, Any]) -> int | None:
    """The run's seed when ``tricl``, ``finetune`` and ``planner`` share one, else None."""
    seeds = set()
    for key in SEED_KEYS:
        section, name = key.split(".")
        seeds.add((params.get(section) or {}).get(name))
    return seeds.pop() if len(seeds) == 1 and None not in seeds else None


def seed_overrides(seed: int) -> list[str]:
    return [f"{key}={int(seed)}" for key in SEED_KEYS]


@dataclass(frozen=True)
class Run:
    """One finished experiment's per-instance scores on one benchmark.

    Args:
        row: its Table 2 row key.
        seed: its seed.
        name: the experiment's name (for the JSON).
        scores: ``{sample_id: {"variant": str, "exec": float | None, "lcs": ..., "corr": ...}}``
            of one split and one decoding.
        probe: the room probe on val, ``{"tricl": acc, "text": acc}`` (None when not measured).
    """

    row: str
    seed: int
    name: str
    scores: Mapping[str, Mapping[str, Any]]
    probe: Mapping[str, float | None] | None = None


def _matrix(runs: Sequence[Run], ids: Sequence[str], metric: str) -> np.ndarray:
    """``(len(ids), len(runs))`` scores in the table's units; NaN where a score is null."""
    out = np.full((len(ids), len(runs)), np.nan)
    for j, run in enumerate(runs):
        for i, sid in enumerate(ids):
            value = (run.scores.get(sid) or {}).get(metric)
            if value is not None:
                out[i, j] = float(value) * PERCENT[metric]
    return out


def _mean(values: np.ndarray) -> float | None:
    """Mean of the finite values (a null score is no score), None without any."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def _round(value: float | None, metric: str) -> float | None:
    return None if value is None else round(value, 3 if metric == "lcs" else 2)


def variant_ids(runs: Sequence[Run], variant: str) -> list[str]:
    """Instances of ``variant`` (``all``: every one) scored by every run, sorted."""
    common = set.intersection(*(set(r.scores) for r in runs)) if runs else set()
    return sorted(sid for sid in common
                  if variant == "all" or runs[0].scores[sid].get("variant") == variant)


def compare_rows(gala: Sequence[Run], other: Sequence[Run], variant: str, metric: str,
                 n_boot: int = 10_000, seed: int = 0) -> dict[str, Any]:
    """``other - gala`` on one variant and metric, paired over instances and seeds.

    Seeds are paired by value (seed s of the row against seed s of GaLa; seeds only one of
    them ran are left out), instances by ``sample_id``; an instance with a null score in
    either row is left out.

    Returns:
        ``{"diff", "low", "high", "n", "seeds", "per_seed", "instance_only"}`` in the table's
        units: ``low`` / ``high`` from :func:`two_level_bootstrap_diff` (seeds and instances
        resampled), ``per_seed`` each seed's own difference, ``instance_only`` the
        ``{"low", "high"}`` of the bootstrap over instances alone (seeds pooled per instance).

    Raises:
        ValueError: when the two rows share no seed or no scored instance.
    """
    seeds = sorted({r.seed for r in gala} & {r.seed for r in other})
    if not seeds:
        raise ValueError("the two rows share no seed: nothing to pair")
    a = [next(r for r in other if r.seed == s) for s in seeds]
    b = [next(r for r in gala if r.seed == s) for s in seeds]
    ids = variant_ids(a + b, variant)
    ma, mb = _matrix(a, ids, metric), _matrix(b, ids, metric)
    keep = np.isfinite(ma).all(axis=1) & np.isfinite(mb).all(axis=1)
    if not keep.any():
        raise ValueError(f"no instance scored by both rows on {variant} {metric}")
    out = two_level_bootstrap_diff(ma[keep], mb[keep], n_boot=n_boot, seed=seed)
    pooled = paired_bootstrap_diff(ma[keep], mb[keep], n_boot=n_boot, seed=seed)
    return {"diff": _round(out["diff"], metric), "low": _round(out["low"], metric),
            "high": _round(out["high"], metric), "n": out["n"], "seeds": seeds,
            "per_seed": [_round(v, metric) for v in out["per_seed"]],
            "instance_only": {"low": _round(pooled["low"], metric),
                              "high": _round(pooled["high"], metric)}}


def benchmark_table(runs: Sequence[Run], variants: Sequence[str], n_boot: int = 10_000,
                    seed: int = 0, with_paper: bool = False) -> list[dict[str, Any]]:
    """Table 2's rows for one benchmark, one split and one decoding.

    Args:
        runs: every finished run (any rows, any seeds); a row without runs is left out.
        variants: the variants shown, in order (``["counterfactual", "normal"]`` or
            ``["all"]``).
        n_boot (int, optional): bootstrap resamples per interval. (default: ``10000``)
        seed (int, optional): the bootstrap's seed. (default: ``0``)
        with_paper (bool, optional): quote the paper's figures beside each row (its Table 2
            is ActPlan-1K's). (default: ``False``)

    Returns:
        one dict per row in the paper's order: ``row``, ``title``, ``seeds``, ``experiments``,
        ``cells[variant][metric]`` = ``{"mean", "per_seed", "n"}`` plus, except on GaLa's own
        row, ``"vs_gala"`` = :func:`compare_rows` (None when the row shares no seed with GaLa,
        or GaLa did not run); ``probe`` = the room probe's mean over seeds.

    Raises:
        ValueError: when a row has two runs with the same seed (the grid must be unambiguous).
    """
    by_row: dict[str, list[Run]] = {}
    for run in runs:
        by_row.setdefault(run.row, []).append(run)
    for key, row_runs in by_row.items():
        seeds = [r.seed for r in row_runs]
        if len(seeds) != len(set(seeds)):
            names = sorted(r.name for r in row_runs)
            raise ValueError(f"row {key} has two runs with one seed ({', '.join(names)}); "
                             "remove one (dvc exp remove) so the table is unambiguous")
    table = []
    for row in ROWS:
        row_runs = sorted(by_row.get(row.key, []), key=lambda r: r.seed)
        if not row_runs:
            continue
        cells: dict[str, dict[str, Any]] = {}
        for variant in variants:
            ids = variant_ids(row_runs, variant)
            cells[variant] = {}
            for metric in METRICS:
                m = _matrix(row_runs, ids, metric)
                per_seed = [_round(_mean(m[:, j]), metric) for j in range(m.shape[1])]
                cell: dict[str, Any] = {"mean": _round(_mean(m), metric), "per_seed": per_seed,
                                        "n": len(ids)}
                if row.key != "gala":
                    shared = {r.seed for r in row_runs} & {r.seed for r in by_row.get("gala", [])}
                    # without a seed in common there is nothing to pair: shown as such
                    cell["vs_gala"] = (compare_rows(by_row["gala"], row_runs, variant, metric,
                                                    n_boot=n_boot, seed=seed)
                                       if shared and ids else None)
                cells[variant][metric] = cell
        probes = [r.probe for r in row_runs if r.probe]
        probe = ({k: _round(_mean(np.array([p[k] for p in probes if p.get(k) is not None],
                                            dtype=float)), "lcs") for k in ("tricl", "text")}
                 if probes else None)
        entry = {"row": row.key, "title": row.title, "seeds": [r.seed for r in row_runs],
                 "experiments": [r.name for r in row_runs], "cells": cells, "probe": probe}
        if with_paper:
            entry["paper"] = {v: dict(zip(METRICS, row.paper[v])) for v in variants
                              if v in row.paper}
        table.append(entry)
    return table


def _fmt(metric: str, value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:.3f}" if metric == "lcs" else f"{value:.1f}"


def _signed(metric: str, value: float) -> str:
    """``+1.2`` / ``−1.2`` (a typographic minus, as in the paper's tables); 0 has no sign."""
    text = _fmt(metric, abs(value))
    if float(text) == 0:
        return text
    return ("+" if value > 0 else "−") + text


def _fmt_diff(metric: str, cmp: Mapping[str, Any]) -> str:
    return (f"{_signed(metric, cmp['diff'])} [{_signed(metric, cmp['low'])}, "
            f"{_signed(metric, cmp['high'])}]")


def markdown(title: str, rows: Sequence[Mapping[str, Any]], variants: Sequence[str],
             with_probe: bool = True) -> str:
    """One benchmark's Table 2 as markdown: ours (mean over seeds, difference from GaLa with
    its 95 % interval), when quoted the paper's figures, and (``with_probe``) the room probe."""
    names = {"counterfactual": "Counterfactual", "normal": "Normal", "all": "All"}
    head = [f"{names[v]} {m.capitalize() if m != 'lcs' else 'LCS'}" for v in variants
            for m in METRICS]
    lines = [f"### {title}", "",
             "| Row | Seeds | " + " | ".join(head) + " |",
             "|---|---:|" + "---:|" * len(head)]
    for row in rows:
        cells = []
        for v in variants:
            for m in METRICS:
                cell = row["cells"][v][m]
                text = _fmt(m, cell["mean"])
                if "vs_gala" in cell:
                    text += f" ({_fmt_diff(m, cell['vs_gala'])})" if cell["vs_gala"] else " (*)"
                cells.append(text)
        lines.append(f"| {row['title']} | {len(row['seeds'])} | " + " | ".join(cells) + " |")
    if any(c.get("vs_gala", True) is None for r in rows for v in r["cells"].values()
           for c in v.values()):
        lines += ["", "(*) no GaLa run with a seed of this row: no paired difference."]
    paper = [r for r in rows if r.get("paper")]
    if paper:
        lines += ["", "The paper's figures (one run each, no intervals):", "",
                  "| Row | " + " | ".join(head) + " |", "|---|" + "---:|" * len(head)]
        for row in paper:
            cells = [_fmt(m, row["paper"].get(v, {}).get(m)) for v in variants for m in METRICS]
            lines.append(f"| {row['title']} | " + " | ".join(cells) + " |")
    probe = [r for r in rows if r.get("probe")] if with_probe else []
    if probe:
        lines += ["", "Room probe on val (TriCL's node embeddings vs the raw text embeddings, "
                      "accuracy, mean over seeds):", "", "| Row | TriCL | Text |", "|---|---:|---:|"]
        for row in probe:
            lines.append(f"| {row['title']} | {_fmt('lcs', row['probe']['tricl'])} | "
                         f"{_fmt('lcs', row['probe']['text'])} |")
    return "\n".join(lines)


def diff_rows(benchmark: str, decoding: str, rows: Sequence[Mapping[str, Any]]) -> list[dict]:
    """Flat ``(benchmark, decoding, variant, metric, row, diff, low, high)`` records of every
    difference from GaLa: the data of Table 2's plot."""
    out = []
    for row in rows:
        for variant, metrics in row["cells"].items():
            for metric, cell in metrics.items():
                if cell.get("vs_gala"):
                    c = cell["vs_gala"]
                    out.append({"benchmark": benchmark, "decoding": decoding,
                                "variant": variant, "metric": metric, "row": row["title"],
                                "diff": c["diff"], "low": c["low"], "high": c["high"],
                                "n": c["n"]})
    return out
