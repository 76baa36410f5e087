"""Table 1 in the paper's layout, for any set of benchmarks: cells, quoted paper rows, markdown.

Each ``evaluate@<benchmark>`` turns its scored plan sets into *cells*, one per (split, method,
decoding, variant) with Exec, LCS, Corr and Goal, and writes them as ``data/table1/<name>.json``
(:func:`benchmark_part`); the ``report`` stage joins the enabled benchmarks' parts
(:func:`joint_table`). A script reads any cell from the JSON by benchmark, split, method and
metric. Units follow the paper: Exec and Corr in %, LCS in [0, 1]. A method with no scored
instance on a benchmark is left out (no row of dashes).
"""

from __future__ import annotations

from typing import Any

METRICS = ("exec", "lcs", "corr", "goal")
VARIANT_ORDER = ("normal", "counterfactual", "all")

# The paper's Table 1 (test split), quoted: Exec % / LCS / Corr %.
PAPER_ROWS = {
    "GaLa": {"actplan1k": {"counterfactual": (55.1, 0.59, 37.2), "normal": (65.8, 0.66, 47.5)},
             "alfred": {"all": (89.9, 0.67, 50.1)}},
    "LLaPa": {"actplan1k": {"counterfactual": (53.2, 0.57, 36.1), "normal": (62.9, 0.62, 45.2)},
              "alfred": {"all": (85.3, 0.62, 48.6)}},
    "InternVL3-8B": {"actplan1k": {"counterfactual": (45.2, 0.53, 28.2),
                                   "normal": (52.9, 0.57, 38.4)},
                     "alfred": {"all": (81.9, 0.58, 45.5)}},
    "GPT-4o": {"actplan1k": {"counterfactual": (49.2, 0.48, 21.4), "normal": (56.5, 0.59, 39.8)},
               "alfred": {"all": (90.4, 0.60, 47.4)}},
}

# plan sources of the evaluate stage -> (method, decoding) in the JSON
SOURCE_METHODS = {"gold": ("gold", None), "gold_2": ("gold_2", None),
                  "gold_2_vs_1": ("gold_cross", "2_vs_1"), "gold_1_vs_2": ("gold_cross", "1_vs_2"),
                  "gpt4v": ("gpt4v", None), "gemini": ("gemini", None)}
METHOD_TITLES = {"retrieval": "Retrieval (nearest training task's plan)",
                 "gold": "Gold plan (style 1)", "gold_2": "Gold plan (style 2)",
                 "gold_cross": "Gold style {decoding}", "gpt4v": "GPT-4V (shipped plans)",
                 "gemini": "Gemini-Pro-1.5 (shipped plans)"}
DECODING_TITLES = {"greedy": "greedy", "verified": "best of N by perceived Exec"}
# scored against themselves (LCS 1 by construction): kept in the JSON as a sanity check of the
# executor, left out of the table
REFERENCE_ONLY = ("gold", "gold_2")
ROW_ORDER = ("retrieval", "tiny", "internvl", "gold_cross", "gpt4v", "gemini", "gold", "gold_2")


def _cells_of_block(block: dict, split: str, method: str, decoding: str | None) -> list[dict]:
    out = []
    for variant in VARIANT_ORDER:
        m = block.get(variant)
        if not m or not m.get("n"):
            continue
        out.append({"split": split, "method": method, "decoding": decoding, "variant": variant,
                    **{k: m.get(k) for k in METRICS}, "n": m["n"]})
    return out


def benchmark_part(name: str, title: str, corr: str, variants: bool,
                   source_metrics: dict[str, dict], planner_metrics: dict[str, dict],
                   planner_backend: str) -> dict[str, Any]:
    """One benchmark's Table 1 cells.

    Args:
        name / title: the benchmark's registry name and display name.
        corr: what its Corr is (``judge`` or ``goal``).
        variants: whether it has normal / counterfactual variants (else one ``all`` column).
        source_metrics: ``{source: aggregate}`` of the plan sources (``metrics.aggregate``).
        planner_metrics: ``{row key: {split: {all|normal|counterfactual: ...}}}`` of the
            planner rows (``planner_rows.score_predictions``).
        planner_backend: ``finetune.backend`` (``tiny`` / ``internvl``), the planner's method.
    """
    cells: list[dict] = []
    for source, agg in source_metrics.items():
        method, decoding = SOURCE_METHODS.get(source, (source, None))
        blocks = agg.get("splits") or {"all": agg}
        for split, block in blocks.items():
            cells.extend(_cells_of_block(block, split, method, decoding))
    for key, by_split in planner_metrics.items():
        method, decoding = {"retrieval": ("retrieval", None),
                            "planner": (planner_backend, "greedy"),
                            "planner_verified": (planner_backend, "verified")}.get(key, (key, None))
        for split, block in by_split.items():
            cells.extend(_cells_of_block(block, split, method, decoding))
    cells.sort(key=lambda c: (c["split"], _row_rank(c["method"]), c["decoding"] or "",
                              VARIANT_ORDER.index(c["variant"])))
    return {"benchmark": name, "title": title, "corr": corr, "variants": variants,
            "cells": cells}


def _row_rank(method: str) -> int:
    return ROW_ORDER.index(method) if method in ROW_ORDER else len(ROW_ORDER)


def _title(method: str, decoding: str | None) -> str:
    if method in ("tiny", "internvl"):
        return f"Planner ({method}, {DECODING_TITLES.get(decoding or '', decoding)})"
    return METHOD_TITLES.get(method, method).format(decoding=(decoding or "").replace("_", " "))


def _fmt(metric: str, value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:.3f}" if metric == "lcs" else f"{100 * value:.1f}"


def _columns(part: dict) -> list[tuple[str, str, str]]:
    """(variant, metric, header) per column of one benchmark; Goal beside Corr where Corr is
    the learned judge (where Corr is the goal check, the two are the same number)."""
    metrics = ["exec", "lcs", "corr"] + (["goal"] if part["corr"] == "judge" else [])
    variants = ("normal", "counterfactual") if part["variants"] else ("all",)
    names = {"exec": "Exec", "lcs": "LCS", "corr": "Corr", "goal": "Goal"}
    out = []
    for v in variants:
        prefix = f"{part['title']} {v.capitalize()}" if part["variants"] else part["title"]
        out += [(v, m, f"{prefix} {names[m]}") for m in metrics]
    return out


def joint_table(parts: list[dict], splits: tuple[str, ...] = ("val", "test"),
                with_paper: bool = True) -> tuple[str, dict[str, Any]]:
    """(markdown, JSON) of Table 1 over the benchmarks' parts, one block per split present."""
    columns = [(p, c) for p in parts for c in _columns(p)]
    present = sorted({c["split"] for p in parts for c in p["cells"]},
                     key=lambda s: (s not in splits, splits.index(s) if s in splits else 0, s))
    shown = [s for s in present if s in splits] or present
    lines: list[str] = []
    for split in shown:
        lines += [f"### Table 1, {split} split", "",
                  "Exec and Corr in %, LCS in [0, 1]; n = scored instances per benchmark. "
                  + "; ".join(f"{p['title']}: Corr = "
                              + ("the learned judge, Goal = the strict goal check"
                                 if p["corr"] == "judge" else "the benchmark's own goal check")
                              for p in parts) + ".", ""]
        lines.append("| Method | " + " | ".join(h for _, (_, _, h) in columns)
                     + " | " + " | ".join(f"{p['title']} n" for p in parts) + " |")
        lines.append("|---|" + "---:|" * (len(columns) + len(parts)))
        rows: dict[tuple[str, str | None], dict] = {}
        for p in parts:
            for c in p["cells"]:
                if c["split"] == split:
                    rows.setdefault((c["method"], c["decoding"]), {})[
                        (p["benchmark"], c["variant"])] = c
        for (method, decoding) in sorted(rows, key=lambda k: (_row_rank(k[0]), k[1] or "")):
            if method in REFERENCE_ONLY:
                continue
            got = rows[(method, decoding)]
            vals = [_fmt(m, got.get((p["benchmark"], v), {}).get(m)) for p, (v, m, _) in columns]
            ns = [str(max((c["n"] for (b, _), c in got.items() if b == p["benchmark"]),
                          default=0)) for p in parts]
            lines.append(f"| {_title(method, decoding)} | " + " | ".join(vals) + " | "
                         + " | ".join(ns) + " |")
        if with_paper:
            for paper_method, by_bench in PAPER_ROWS.items():
                vals = []
                for p, (v, m, _) in columns:
                    triple = by_bench.get(p["benchmark"], {}).get(v)
                    if triple is None or m == "goal":
                        vals.append("–")
                    else:
                        x = triple[("exec", "lcs", "corr").index(m)]
                        vals.append(f"{x:.2f}" if m == "lcs" else f"{x:.1f}")
                if any(x != "–" for x in vals):
                    lines.append(f"| {paper_method} (quoted from the paper, test split) | "
                                 + " | ".join(vals) + " | " + " | ".join("" for _ in parts)
                                 + " |")
        lines.append("")
    data = {"benchmarks": {p["benchmark"]: {"title": p["title"], "corr": p["corr"],
                                            "variants": p["variants"]} for p in parts},
            "cells": [{"benchmark": p["benchmark"], **c} for p in parts for c in p["cells"]],
            "paper": [{"method": m, "benchmark": b, "split": "test", "variant": v,
                       "exec": t[0] / 100, "lcs": t[1], "corr": t[2] / 100}
                      for m, by_bench in PAPER_ROWS.items() for b, by_v in by_bench.items()
                      for v, t in by_v.items()]}
    return "\n".join(lines), data


def headline(part: dict, extra: dict[str, Any], split: str = "val") -> dict[str, Any]:
    """The few numbers ``dvc metrics show`` prints for one benchmark: the planner rows' and
    retrieval's Exec / LCS / Corr on ``split`` (all variants pooled), plus ``extra``
    (the judge's agreement, the semantics AUROC, the probe)."""
    out: dict[str, Any] = {}
    for c in part["cells"]:
        if c["split"] == split and c["variant"] == "all" and \
                c["method"] in ("retrieval", "tiny", "internvl"):
            key = c["method"] + (f"_{c['decoding']}" if c["decoding"] else "")
            out[key] = {m: None if c[m] is None else round(c[m], 4)
                        for m in ("exec", "lcs", "corr")}
    return {split: out, **extra}
