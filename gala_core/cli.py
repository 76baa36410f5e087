"""``gala``: inspect artifacts, evaluate plans, run a stage outside DVC.

Errors caused by input (a missing file, a bad parameter) print one line naming the file and
the problem and exit with status 2; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from gala_core.errors import GalaError, run_guarded  # noqa: F401 (re-exported)


def inspect_artifact(path: str, rows: int = 5) -> None:
    """Print an artifact's schema (with column docs), row count and first rows."""
    import polars as pl

    from gala_core.data import schema
    from gala_core.data.io import read_table

    table = read_table(path)
    known = next((name for name, s in schema.ARTIFACTS.items()
                  if s.names == table.schema.names), None)
    print(f"{path}: {table.num_rows} rows, {table.num_columns} columns"
          + (f" ({known} artifact)" if known else ""))
    print(schema.describe(schema.ARTIFACTS[known] if known else table.schema))
    with pl.Config(tbl_cols=-1, fmt_str_lengths=40, tbl_width_chars=160):
        print(pl.from_arrow(table).head(rows))


def evaluate_command(dataset: str, plans: str, out: str, params_path: str,
                     dataset_name: str = "auto", agreement: bool = False) -> None:
    """Score one plan source on dataset roots; write metrics.json, samples.parquet, table1.md.

    Each root is read by the adapter its layout calls for. Corr comes from the judge of
    ``evaluate.judge`` (default: the fitted judge shipped with the package), so a root holding
    only unseen activities, without a train split or a DVC cache, is scored the same way as
    the pipeline scores its own data.
    """
    import time
    from pathlib import Path

    from gala_core.benchmarks.actplan1k.dataset import LABELS
    from gala_core.benchmarks.registry import load_dataset
    from gala_core.config import load_params
    from gala_core.evaluation import metrics as ev
    from gala_core.evaluation import reports as rep
    cfg = load_params(params_path).get("evaluate", {}) if Path(params_path).exists() else {}
    from gala_core.benchmarks.registry import detect_dataset

    t0 = time.perf_counter()
    roots = [dataset] if isinstance(dataset, str) else list(dataset)
    samples, notes = [], []
    for root in roots:  # each root read by the adapter its layout calls for
        name = detect_dataset(root) if dataset_name == "auto" else dataset_name
        extra = {"step_instructions": True} if name == "alfred" else {}
        found, found_notes = load_dataset(name, root, progress=False, **extra)
        samples.extend(found)
        notes.extend(found_notes)
    sources = [plans] + ([s for s in LABELS if s != plans] if agreement else [])
    rows, metrics, lines = ev.run_sources(samples, sources, cfg)
    ev.write_source_outputs(out, plans, rows[plans], metrics[plans])
    if any(s.get("dataset") == "alfred" for s in samples):
        from gala_core.benchmarks.alfred import executor as alfred
        from gala_core.data.io import write_json, write_text

        write_text(alfred.table1_both({ev.source_key(plans): rows[plans]}, samples,
                                      ev.SOURCE_TITLES), Path(out) / "table1.md")
        by_dataset: dict[str, set[str]] = {}
        for s in samples:
            by_dataset.setdefault(s.get("dataset") or "actplan1k", set()).add(s["sample_id"])
        if len(by_dataset) > 1:  # one metrics block per benchmark, never pooled
            per = {name: ev.aggregate([r for r in rows[plans] if r["sample_id"] in ids])
                   for name, ids in sorted(by_dataset.items())}
            write_json(per, Path(out) / "metrics.json")
            lines.extend(ev.summary_line(f"{plans} on {name}", m, 0.0).rsplit(";", 1)[0]
                         for name, m in per.items())
    if agreement:
        report = rep.write_agreement(out, samples, rows, cfg.get("agreement_fit_split", "train"))
        lines.append(rep.agreement_summary(report))
    for line in notes + lines:
        print(f"[evaluate] {line}")
    print(f"[evaluate] wrote {out}/metrics.json, samples.parquet, table1.md"
          + (", agreement.json" if agreement else "") + f" ({time.perf_counter() - t0:.1f}s)")


def demo_data_command(out: str, n: int, seed: int, frames: bool = True) -> None:
    """Write ``n`` generated instances (ActPlan-1K layout) under ``out``."""
    import time

    from gala_core.benchmarks.demo.generate import generate

    t0 = time.perf_counter()
    manifest = generate(out, n, seed, frames=frames)
    split = ", ".join(f"{k} {v}" for k, v in manifest["instances_per_split"].items())
    print(f"[demo-data] wrote {n} instances ({split}) in {manifest['households']} households to "
          f"{out} ({time.perf_counter() - t0:.1f}s); read them with "
          f"dataset.name=demo dataset.root={out}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gala", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("inspect", help="print an artifact's schema, row count and head")
    p.add_argument("path")
    p.add_argument("-n", "--rows", type=int, default=5)
    p = sub.add_parser("evaluate", help="score plans: Exec, LCS, Corr (the judge), Goal "
                                         "(normal / counterfactual)")
    p.add_argument("--dataset", required=True, action="append",
                   help="ActPlan-1K root (either public layout) or ALFRED json_2.1.0 tree, "
                        "recognised by its layout; repeat for a Table 1 with both")
    p.add_argument("--plans", required=True,
                   help="gold | gold_2 | gpt4v | gemini | gold_2_vs_1 | gold_1_vs_2 (a gold "
                        "style against the other style's reference) | a .parquet/.jsonl of "
                        "sample_id, plan")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--params", default="params.yaml",
                   help="params file whose 'evaluate' section is used (default: params.yaml; "
                        "built-in defaults when absent)")
    p.add_argument("--agreement", action="store_true",
                   help="also score the shipped GPT-4V and Gemini plans and report agreement "
                        "of Corr, Goal and LCS >= t with the human labels")
    p = sub.add_parser("demo-data", help="generate households in the ActPlan-1K layout "
                                         "(gold plans checked by the simulator)")
    p.add_argument("--n", type=int, default=40, help="instances (default 40)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--out", required=True, help="output folder (replaced)")
    p.add_argument("--no-frames", action="store_true", help="skip the floor-plan PNGs")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "inspect":
        return run_guarded(lambda: inspect_artifact(args.path, args.rows))
    if args.command == "evaluate":
        return run_guarded(lambda: evaluate_command(args.dataset, args.plans, args.out,
                                                    args.params, agreement=args.agreement))
    if args.command == "demo-data":
        return run_guarded(lambda: demo_data_command(args.out, args.n, args.seed,
                                                     frames=not args.no_frames))
    return 1  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
