"""The `gala` command and params composition."""

from __future__ import annotations

import pyarrow as pa

from gala_core.cli import main
from gala_core.data import schema
from gala_core.data.io import read_table, write_table
from gala_core.params import main as params_main
from tests.support.paths import REPO_ROOT


def _objects_row(**kw):
    row = {"sample_id": "s", "object_id": "cup.n.01_1", "label": "cup", "category": "cup.n.01",
           "attributes": ["dusty"], "frame": None, "bbox": None, "x": 0.0, "y": 1.0,
           "score": 1.0, "backend": "scene_graph"}
    return {**row, **kw}


def test_inspect_prints_schema_docs_rows_and_head(tmp_path, capsys):
    path = tmp_path / "objects.parquet"
    write_table([_objects_row(), _objects_row(object_id="cup.n.01_2")], path, schema.OBJECTS)
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 rows, 12 columns (objects artifact)" in out
    assert "state predicates" in out and "cup.n.01_2" in out


def test_inspect_missing_and_corrupt_files(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "none.parquet")]) == 2
    assert "artifact not found" in capsys.readouterr().err
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"PAR1 garbage")
    assert main(["inspect", str(bad)]) == 2
    assert "not a readable Parquet file" in capsys.readouterr().err


def test_writes_are_atomic_and_validated(tmp_path):
    path = tmp_path / "objects.parquet"
    write_table([_objects_row()], path, schema.OBJECTS)
    before = path.read_bytes()
    bad = _objects_row()
    del bad["label"]
    try:
        write_table([bad], path, schema.OBJECTS)
    except ValueError as exc:
        assert "missing columns ['label']" in str(exc)
    else:
        raise AssertionError("a row without 'label' was written")
    assert path.read_bytes() == before  # the previous artifact is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["objects.parquet"]  # no temp file left
    assert read_table(path, schema.OBJECTS).num_rows == 1
    write_table([_objects_row()], tmp_path / "again.parquet", schema.OBJECTS)
    assert (tmp_path / "again.parquet").read_bytes() == before  # deterministic bytes


def test_a_stream_writes_the_bytes_of_one_write_and_is_atomic(tmp_path):
    from gala_core.data.io import ParquetStream

    rows = [{"sample_id": f"s{i // 7}", "object_id": f"o{i}", "hyperedge_id": f"e{i % 5}",
             "member": i % 3 == 0, "score": i / 100} for i in range(100)]
    write_table(rows, tmp_path / "one.parquet", schema.MEMBERSHIP)
    with ParquetStream(tmp_path / "parts.parquet", schema.MEMBERSHIP) as stream:
        for k in range(0, 100, 30):  # parts of rows and of tables
            part = rows[k:k + 30]
            stream.write(part if k % 60 else pa.Table.from_pylist(part, schema.MEMBERSHIP))
    assert (tmp_path / "parts.parquet").read_bytes() == (tmp_path / "one.parquet").read_bytes()
    with ParquetStream(tmp_path / "small.parquet", schema.MEMBERSHIP, row_group_rows=40) as s:
        s.write(rows)
    import pyarrow.parquet as pq

    assert pq.ParquetFile(tmp_path / "small.parquet").metadata.num_row_groups == 3
    assert read_table(tmp_path / "small.parquet").to_pylist() == \
        read_table(tmp_path / "one.parquet").to_pylist()
    write_table([], tmp_path / "empty.parquet", schema.MEMBERSHIP)
    with ParquetStream(tmp_path / "empty2.parquet", schema.MEMBERSHIP):
        pass
    assert (tmp_path / "empty2.parquet").read_bytes() == \
        (tmp_path / "empty.parquet").read_bytes()
    try:
        with ParquetStream(tmp_path / "failed.parquet", schema.MEMBERSHIP) as stream:
            stream.write(rows[:3])
            raise RuntimeError("stage failed")
    except RuntimeError:
        pass
    assert not (tmp_path / "failed.parquet").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left


def test_every_schema_column_is_documented():
    for name, s in schema.ARTIFACTS.items():
        assert isinstance(s, pa.Schema) and len(set(s.names)) == len(s.names), name
        text = schema.describe(s)
        for field in s:
            doc = field.metadata and field.metadata[b"doc"].decode()
            assert doc, f"{name}.{field.name}"
            assert f"  {field.name}: " in text and doc in text, f"{name}.{field.name}"
    # the evaluation artifact carries the judge beside the strict check
    assert {"corr", "goal", "judge_score", "judge_features", "lcs"} <= set(
        schema.EVAL_SAMPLES.names)


def test_committed_params_are_the_composition_of_conf():
    import os

    cwd = os.getcwd()
    os.chdir(REPO_ROOT)
    try:
        assert params_main(["--check"]) == 0
    finally:
        os.chdir(cwd)
