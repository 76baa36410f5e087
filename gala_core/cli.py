"""``gala``: inspect artifacts, evaluate plans, run a stage outside DVC.

Errors caused by input (a missing file, a bad parameter) print one line naming the file and
the problem and exit with status 2; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Callable, Sequence

from gala_core.errors import GalaError


def run_guarded(fn: Callable[[], object]) -> int:
    """Run ``fn``; turn a GalaError into a one-line message and exit status 2."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        fn()
    except GalaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0


def inspect_artifact(path: str, rows: int = 5) -> None:
    """Print an artifact's schema (with column docs), row count and first rows."""
    import polars as pl

    from gala_core import schema
    from gala_core.io import read_table

    table = read_table(path)
    known = next((name for name, s in schema.ARTIFACTS.items()
                  if s.names == table.schema.names), None)
    print(f"{path}: {table.num_rows} rows, {table.num_columns} columns"
          + (f" ({known} artifact)" if known else ""))
    print(schema.describe(schema.ARTIFACTS[known] if known else table.schema))
    with pl.Config(tbl_cols=-1, fmt_str_lengths=40, tbl_width_chars=160):
        print(pl.from_arrow(table).head(rows))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gala", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("inspect", help="print an artifact's schema, row count and head")
    p.add_argument("path")
    p.add_argument("-n", "--rows", type=int, default=5)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "inspect":
        return run_guarded(lambda: inspect_artifact(args.path, args.rows))
    return 1  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
