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


# pq.write_table's own row-group size: a stream cut at it writes the bytes write_table would
DEFAULT_ROW_GROUP_ROWS = 1024 * 1024


class ParquetStream:
    """Write a Parquet artifact part by part, holding at most one row group in memory.

    Parts (row dicts or tables) are buffered and written as row groups of ``row_group_rows``
    rows, each from one contiguous chunk, so a stream with the default size writes the same
    bytes as :func:`write_table` of all its parts at once (checked by a test); a smaller size
    bounds the memory of wide rows (embeddings). Atomic like :func:`write_table`: the file
    appears under ``dest`` only when :meth:`close` succeeds; use it as a context manager.
    """

    def __init__(self, dest: str | Path, schema: pa.Schema,
                 row_group_rows: int = DEFAULT_ROW_GROUP_ROWS):
        self.schema, self.row_group_rows, self.rows = schema, row_group_rows, 0
        self._atomic = atomic_path(dest)
        self._tmp = self._atomic.__enter__()
        self._writer = pq.ParquetWriter(self._tmp, schema, compression="zstd",
                                        write_statistics=False, store_schema=True)
        self._parts: list[pa.Table] = []
        self._buffered = 0

    def write(self, part: pa.Table | list[dict[str, Any]]) -> None:
        table = to_table(part, self.schema) if isinstance(part, list) else part.cast(self.schema)
        if table.num_rows == 0:
            return
        self._parts.append(table)
        self._buffered += table.num_rows
        self.rows += table.num_rows
        while self._buffered >= self.row_group_rows:
            self._flush(self.row_group_rows)

    def _flush(self, n: int) -> None:
        full = pa.concat_tables(self._parts).combine_chunks()
        self._writer.write_table(full.slice(0, n), row_group_size=n)
        rest = full.slice(n)
        self._parts = [rest] if rest.num_rows else []
        self._buffered = rest.num_rows

    def close(self) -> None:
        if self._buffered or self.rows == 0:  # an empty artifact still gets its (empty) group
            table = (pa.concat_tables(self._parts).combine_chunks() if self._parts
                     else self.schema.empty_table())
            self._writer.write_table(table, row_group_size=max(1, table.num_rows))
        self._parts, self._buffered = [], 0
        self._writer.close()
        self._atomic.__exit__(None, None, None)

    def __enter__(self) -> ParquetStream:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
            return
        self._writer.close()
        self._atomic.__exit__(exc_type, exc, tb)  # removes the temporary file


def read_table(path: str | Path, schema: pa.Schema | None = None,
               columns: list[str] | None = None) -> pa.Table:
    """A Parquet artifact, checked against ``schema`` (its columns, cast to its types);
    ``columns``: read only these (a stage that needs few columns of a wide file)."""
    path = Path(path)
    if not path.exists():
        raise GalaError("artifact not found (run the stage that produces it first)", path=path)
    try:
        if columns is not None:
            missing = [c for c in columns if c not in pq.read_schema(path).names]
            if missing:
                raise GalaError(f"artifact lacks columns {missing}; rerun the stage that "
                                "writes it", path=path)
        table = pq.read_table(path, columns=columns)
    except (pa.ArrowInvalid, OSError) as exc:
        raise GalaError(f"not a readable Parquet file ({exc})", path=path) from None
    if schema is not None:
        wanted = schema if columns is None else pa.schema([schema.field(c) for c in columns])
        missing = [n for n in wanted.names if n not in table.column_names]
        if missing:
            raise GalaError(f"artifact lacks columns {missing}; rerun the stage that writes it",
                            path=path)
        table = table.select(wanted.names).cast(wanted)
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
