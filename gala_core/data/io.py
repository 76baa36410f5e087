"""Atomic, validated, deterministic artifact I/O.

Every artifact is written to a temporary file beside its destination and renamed into place,
so an interrupted stage never leaves a half-written file that DVC would cache.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from gala_core.errors import GalaError


@contextmanager
def atomic_path(dest: str | Path) -> Iterator[Path]:
    """Yield a temporary path in ``dest``'s folder; rename it to ``dest`` on success."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, dest)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def to_table(rows: list[dict[str, Any]], schema: pa.Schema) -> pa.Table:
    """Build a table from row dicts, checking that the keys are exactly the schema's columns.

    A nullable column a row leaves out is null (so adding a nullable column to a schema does
    not break writers that predate it); any other missing or extra key is an error.
    """
    names = set(schema.names)
    optional = {f.name for f in schema if f.nullable}
    for i, row in enumerate(rows):
        if set(row) != names:
            missing, extra = names - set(row) - optional, set(row) - names
            if missing or extra:
                raise ValueError(f"row {i}: missing columns {sorted(missing)}, extra "
                                 f"{sorted(extra)}")
    columns = {name: [row.get(name) for row in rows] for name in schema.names}
    return pa.Table.from_pydict(columns, schema=schema)


def write_table(table_or_rows: pa.Table | list[dict[str, Any]], dest: str | Path,
                schema: pa.Schema) -> pa.Table:
    """Validate against ``schema`` and write Parquet atomically (no timestamps: deterministic)."""
    table = (to_table(table_or_rows, schema) if isinstance(table_or_rows, list)
             else table_or_rows.cast(schema))
    with atomic_path(dest) as tmp:
        pq.write_table(table, tmp, compression="zstd", write_statistics=False,
                       store_schema=True)
    return table


def read_table(path: str | Path, schema: pa.Schema | None = None) -> pa.Table:
    path = Path(path)
    if not path.exists():
        raise GalaError("artifact not found (run the stage that produces it first)", path=path)
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise GalaError(f"not a readable Parquet file ({exc})", path=path) from None
    if schema is not None:
        missing = [n for n in schema.names if n not in table.column_names]
        if missing:
            raise GalaError(f"artifact lacks columns {missing}; rerun the stage that writes it",
                            path=path)
        table = table.select(schema.names).cast(schema)
    return table


def write_json(obj: Any, dest: str | Path) -> None:
    with atomic_path(dest) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, ensure_ascii=False) + "\n")


def read_json(path: str | Path) -> Any:
    """A JSON artifact, or a GalaError naming the file (missing or not JSON)."""
    path = Path(path)
    if not path.is_file():
        raise GalaError("file not found", path=path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise GalaError(f"not valid JSON: {exc}", path=path) from None


def write_text(text: str, dest: str | Path) -> None:
    with atomic_path(dest) as tmp:
        tmp.write_text(text, encoding="utf-8")
