"""prepare: the ActPlan-1K adapter on the real data and on bad inputs."""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

import pytest

from gala_core.benchmarks.actplan1k.dataset import fallback_split, load_instances
from gala_core.benchmarks.registry import load_dataset
from gala_core.data.bddl import parse_problem
from gala_core.errors import BddlError, ConfigError, DatasetError

ANNOTATED = "Beechwood_0_int/assembling_gift_baskets"


@pytest.fixture(scope="module")
def rows(actplan_root):
    rows, notes = load_instances(actplan_root, progress=False)
    assert notes == []
    return rows


def test_counts_match_the_release(rows):
    assert len(rows) == 321
    assert Counter(r["split"] for r in rows) == {"train": 240, "val": 81}
    assert Counter(r["variant"] for r in rows) == {"normal": 223, "counterfactual": 98}
    assert len({r["sample_id"] for r in rows}) == 321
    assert all(r["split_source"] == "activities.txt" for r in rows)


def test_annotated_pair_is_merged_with_frames(rows):
    pair = [r for r in rows if r["sample_id"].startswith(ANNOTATED)]
    assert len(pair) == 2
    for r in pair:
        assert r["sources"] == ["jsonl", "annotation"]
        assert len(r["frames"]) == 3 and all(f.endswith(".png") for f in r["frames"])
        assert r["bddl_path"].startswith("annotation/")
    assert all(not r["frames"] for r in rows if not r["sample_id"].startswith(ANNOTATED))


def test_problems_exactly_for_malformed(rows):
    for r in rows:
        try:
            parse_problem(r["bddl"], r["bddl_path"])
            malformed = False
        except BddlError:
            malformed = True
        assert bool(r["problems"]) == malformed, r["sample_id"]
        assert r["bddl_ok"] == (not malformed)
    bad = [r for r in rows if r["problems"]]
    assert bad and all("line " in r["problems"][0] and ".bddl" in r["problems"][0] for r in bad)


def test_plans_and_labels(rows, actplan_root):
    r = next(r for r in rows if r["sample_id"] == f"{ANNOTATED}/0/sample_0")
    assert r["gold_1"][:2] == ["walk_to(table_with_cookies)", "grab(cookie)"]
    assert r["gold_2"] and r["gpt4v_correct"] is True
    lines = (actplan_root / "bleu-cls/data/finetuning_data.jsonl").read_text().splitlines()
    raw = [json.loads(line) for line in lines if line.strip()]
    for model, column in (("gpt", "gpt4v_correct"), ("gemini", "gemini_correct")):
        assert sum(r[column] is True for r in rows) == sum(bool(x[f"pos_{model}"]) for x in raw)
        assert sum(r[column] is False for r in rows) == sum(bool(x[f"neg_{model}"]) for x in raw)
    assert all(r["gpt4v_correct"] is not None and r["gemini_correct"] is not None for r in rows)
    assert all(r["gold_1"] for r in rows)
    assert all(r["task"] for r in rows)


def test_missing_and_empty_root(tmp_path):
    with pytest.raises(DatasetError, match="does not exist") as info:
        load_instances(tmp_path / "nope", progress=False)
    assert str(tmp_path / "nope") in str(info.value)
    with pytest.raises(DatasetError, match="no ActPlan-1K instances"):
        load_instances(tmp_path, progress=False)
    with pytest.raises(ConfigError, match="unknown benchmark 'alfred2'"):
        load_dataset("alfred2", tmp_path, {})


def _copy_annotated(actplan_root: Path, dest: Path) -> Path:
    shutil.copytree(actplan_root / "annotation" / ANNOTATED, dest / "annotation" / ANNOTATED)
    return dest


def test_annotation_only_layout_and_corrupt_frame(actplan_root, tmp_path):
    root = _copy_annotated(actplan_root, tmp_path)
    frame = sorted((root / "annotation" / ANNOTATED / "1" / "sample_0").glob("*.png"))[0]
    frame.write_bytes(b"not a png at all")
    rows, _ = load_instances(root, progress=False)
    assert len(rows) == 2
    normal, cf = sorted(rows, key=lambda r: r["variant_index"])
    assert normal["problems"] == [] and len(normal["frames"]) == 3
    assert len(cf["frames"]) == 2
    assert len(cf["problems"]) == 1 and frame.name in cf["problems"][0]
    assert "unreadable" in cf["problems"][0]
    assert normal["split_source"] == "seeded_fallback"  # no activities.txt in this copy
    assert normal["gold_1"] and normal["gpt4v_plan"] and normal["gpt4v_correct"] is None


def test_bddl_syntax_error_is_recorded_not_raised(actplan_root, tmp_path):
    root = _copy_annotated(actplan_root, tmp_path)
    bddl = root / "annotation" / ANNOTATED / "0" / "problem0.bddl"
    bddl.write_text(bddl.read_text().replace("(:init", "(:init (ontop cookie.n.01_1", 1))
    rows, _ = load_instances(root, progress=False)
    bad = next(r for r in rows if r["variant_index"] == 0)
    assert not bad["bddl_ok"]
    assert "problem0.bddl" in bad["problems"][0] and "line" in bad["problems"][0]


def test_malformed_jsonl_line_is_skipped_with_note(actplan_root, tmp_path):
    data = tmp_path / "bleu-cls" / "data"
    data.mkdir(parents=True)
    src = (actplan_root / "bleu-cls/data/finetuning_data.jsonl").read_text().splitlines()[:3]
    (data / "finetuning_data.jsonl").write_text("\n".join([src[0], "{broken", src[1]]) + "\n")
    shutil.copytree(actplan_root / "bddl", tmp_path / "bddl")
    rows, notes = load_instances(tmp_path, progress=False)
    assert len(rows) == 2
    assert len(notes) == 1 and "finetuning_data.jsonl:2" in notes[0]
    first = json.loads(src[0])
    assert rows[0]["activity"] in (first["activity"], json.loads(src[1])["activity"])


def test_fallback_split_is_deterministic_and_activity_level():
    fractions = {"train": 0.6, "val": 0.2, "test": 0.2}
    names = [f"activity_{i}" for i in range(300)]
    a = [fallback_split(n, 3, fractions) for n in names]
    assert a == [fallback_split(n, 3, fractions) for n in names]
    share = Counter(a)
    assert set(share) == {"train", "val", "test"}
    assert 0.5 < share["train"] / 300 < 0.7
    assert a != [fallback_split(n, 4, fractions) for n in names]
