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
                     dataset_name: str = "actplan1k", agreement: bool = False) -> None:
    """Score one plan source on a dataset root; write metrics.json, samples.parquet, table1.md.

    Corr comes from the judge of ``evaluate.judge`` (default: the fitted judge shipped with
    the package), so a root holding only unseen activities, without a train split or a DVC
    cache, is scored the same way as the pipeline scores its own data.
    """
    import time
    from pathlib import Path

    from gala_core.config import load_params
    from gala_core.data.datasets import load_dataset
    from gala_core.data.datasets.actplan1k import LABELS
    from gala_core.evaluation import metrics as ev
    from gala_core.evaluation import reports as rep
    cfg = load_params(params_path).get("evaluate", {}) if Path(params_path).exists() else {}
    t0 = time.perf_counter()
    samples, notes = load_dataset(dataset_name, dataset, progress=False)
    sources = [plans] + ([s for s in LABELS if s != plans] if agreement else [])
    rows, metrics, lines = ev.run_sources(samples, sources, cfg)
    ev.write_source_outputs(out, plans, rows[plans], metrics[plans])
    if agreement:
        report = rep.write_agreement(out, samples, rows, cfg.get("agreement_fit_split", "train"))
        lines.append(rep.agreement_summary(report))
    for line in notes + lines:
        print(f"[evaluate] {line}")
    print(f"[evaluate] wrote {out}/metrics.json, samples.parquet, table1.md"
          + (", agreement.json" if agreement else "") + f" ({time.perf_counter() - t0:.1f}s)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gala", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("inspect", help="print an artifact's schema, row count and head")
    p.add_argument("path")
    p.add_argument("-n", "--rows", type=int, default=5)
    p = sub.add_parser("evaluate", help="score plans: Exec, LCS, Corr (the judge), Goal "
                                         "(normal / counterfactual)")
    p.add_argument("--dataset", required=True, help="ActPlan-1K root (either public layout)")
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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "inspect":
        return run_guarded(lambda: inspect_artifact(args.path, args.rows))
    if args.command == "evaluate":
        return run_guarded(lambda: evaluate_command(args.dataset, args.plans, args.out,
                                                    args.params, agreement=args.agreement))
    return 1  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
