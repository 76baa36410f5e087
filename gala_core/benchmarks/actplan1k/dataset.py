"""ActPlan-1K adapter: one ``samples.parquet`` row per instance, from either public layout.

(a) the full annotation tree ``annotation/<scene>/<activity>/<variant>/sample_<k>/`` with
    frames, ``plan_gold_*.txt``, ``plan_gpt-4v.txt``, ``plan_gemini.txt``, and beside
    ``sample_<k>/`` the ``problem<v>.bddl`` and ``task_description_<v>.txt``;
(b) the text-only release: ``bleu-cls/data/finetuning_data.jsonl`` (rows with ``path``,
    ``activity``, gold plans and human-labelled model plans), ``bleu-cls/data/activities.txt``
    (activity<TAB>split) and ``bddl/activity_definitions/<activity>/``.

Where both describe an instance (same ``<scene>/<activity>/<variant>/sample_<k>``), they are
merged: the jsonl's plans and labels are the benchmark's own and win; the annotation tree adds
frames and fills what the jsonl lacks; its instance-specific BDDL and task text win over the
activity definitions.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core.data.bddl import parse_problem
from gala_core.data.plans import split_steps
from gala_core.data.sources import LABELS, SHIPPED_SOURCES, SOURCE_TITLES  # noqa: F401 (re-exported)
from gala_core.errors import BddlError, DatasetError

log = logging.getLogger(__name__)

JSONL = Path("bleu-cls/data/finetuning_data.jsonl")
ACTIVITIES = Path("bleu-cls/data/activities.txt")
DEFINITIONS = Path("bddl/activity_definitions")
ANNOTATION = Path("annotation")
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
SPLITS = ("train", "val", "test")



def variant_name(index: int) -> str:
    return "normal" if index == 0 else "counterfactual"


def read_activity_splits(root: Path) -> dict[str, str]:
    path = root / ACTIVITIES
    if not path.exists():
        return {}
    splits: dict[str, str] = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != 2 or parts[1].strip() not in SPLITS:
            raise DatasetError(f"line {lineno}: expected 'activity<TAB>train|val|test', got "
                               f"{line!r}", path=path)
        splits[parts[0].strip()] = parts[1].strip()
    return splits


def fallback_split(activity: str, seed: int, fractions: dict[str, float]) -> str:
    """Activity-level split from a seeded hash, for activities missing from activities.txt.

    Hashing the activity name (not the instance) keeps every instance of an activity in one
    split, as the benchmark's own split does, and is stable across runs and machines.
    """
    digest = hashlib.sha256(f"{seed}:{activity}".encode()).digest()
    u = int.from_bytes(digest[:8], "big") / 2**64
    total = sum(fractions.values()) or 1.0
    acc = 0.0
    for name in SPLITS:
        acc += fractions.get(name, 0.0) / total
        if u < acc:
            return name
    return SPLITS[-1]


def _instance_key(parts: tuple[str, ...], where: str) -> tuple[str, str, int, str]:
    """(scene, activity, variant, sample_k) from ``<scene>/<activity>/<variant>/sample_<k>``."""
    if len(parts) != 4 or not parts[3].startswith("sample_") or not parts[2].isdigit():
        raise ValueError(f"{where}: path does not end in <scene>/<activity>/<variant>/sample_<k>")
    return parts[0], parts[1], int(parts[2]), parts[3]


def _read_plan_file(path: Path) -> list[str]:
    return split_steps(path.read_text(encoding="utf-8", errors="replace")) if path.exists() else []


def _first_plan(value: Any) -> list[str]:
    if isinstance(value, list) and value and isinstance(value[0], str):
        return split_steps(value[0])
    if isinstance(value, str):
        return split_steps(value)
    return []


def _labelled_plan(row: dict, model: str) -> tuple[list[str], bool | None, str | None]:
    """(plan, human label, problem) from ``pos_<model>`` / ``neg_<model>``."""
    pos, neg = _first_plan(row.get(f"pos_{model}")), _first_plan(row.get(f"neg_{model}"))
    if pos and neg:
        return pos, None, f"both pos_{model} and neg_{model} are set: human label ambiguous"
    if pos:
        return pos, True, None
    if neg:
        return neg, False, None
    return [], None, None


def _frame_ok(path: Path) -> str | None:
    """None when the image decodes, else the reason."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.verify()
        with Image.open(path) as img:
            img.load()
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as exc:
        return f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # noqa: BLE001 - plugins (ultralytics patches PIL for HEIF) raise others
        return f"{type(exc).__name__}: {exc}"
    return None


def read_jsonl(root: Path) -> tuple[dict[tuple, dict], list[str]]:
    path = root / JSONL
    records: dict[tuple, dict] = {}
    skipped: list[str] = []
    if not path.exists():
        return records, skipped
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}:{lineno}"
        try:
            row = json.loads(line)
            if not isinstance(row, dict) or not isinstance(row.get("path"), str):
                raise ValueError(f"{where}: no 'path' field")
            rel = Path(row["path"])
            key = _instance_key(rel.parts[-4:], where)
        except (json.JSONDecodeError, ValueError) as exc:
            skipped.append(f"{where}: skipped ({exc.__class__.__name__}: {exc})"
                           if isinstance(exc, json.JSONDecodeError) else f"{exc}; skipped")
            continue
        if key in records:
            skipped.append(f"{where}: duplicate instance {'/'.join(map(str, key))}; skipped")
            continue
        records[key] = row
    return records, skipped


def scan_annotation(root: Path) -> dict[tuple, Path]:
    base = root / ANNOTATION
    found: dict[tuple, Path] = {}
    if not base.is_dir():
        return found
    for sample_dir in sorted(base.glob("*/*/*/sample_*")):
        if not sample_dir.is_dir():
            continue
        try:
            key = _instance_key(sample_dir.relative_to(base).parts, str(sample_dir))
        except ValueError:
            continue
        found[key] = sample_dir
    return found


def load_instances(root: str | Path, *, seed: int = 0,
                   fallback_fractions: dict[str, float] | None = None,
                   progress: bool = True) -> tuple[list[dict], list[str]]:
    """Read every instance under ``root``; return (samples rows, dataset-level notes)."""
    root = Path(root)
    if not root.exists():
        raise DatasetError("dataset root does not exist (dataset.root / --dataset)", path=root)
    if not root.is_dir():
        raise DatasetError("dataset root is not a folder", path=root)
    fractions = fallback_fractions or {"train": 0.7, "val": 0.15, "test": 0.15}
    splits = read_activity_splits(root)
    jsonl, notes = read_jsonl(root)
    annotated = scan_annotation(root)
    keys = sorted(set(jsonl) | set(annotated))
    if not keys:
        raise DatasetError(
            f"no ActPlan-1K instances found: expected {ANNOTATION}/<scene>/<activity>/<variant>/"
            f"sample_<k>/ or {JSONL}", path=root)

    rows = []
    for key in tqdm(keys, desc="prepare", unit="sample", disable=not progress):
        rows.append(_build_row(root, key, jsonl.get(key), annotated.get(key), splits, seed,
                               fractions))
    return rows, notes


def _build_row(root: Path, key: tuple, record: dict | None, sample_dir: Path | None,
               splits: dict[str, str], seed: int, fractions: dict[str, float]) -> dict:
    scene, activity, variant_index, sample = key
    sample_id = f"{scene}/{activity}/{variant_index}/{sample}"
    problems: list[str] = []
    warnings: list[str] = []
    sources = (["jsonl"] if record is not None else []) + (["annotation"] if sample_dir else [])
    if record is not None and record.get("activity") not in (None, activity):
        warnings.append(f"jsonl activity {record.get('activity')!r} differs from the path's "
                        f"{activity!r}; used the path's")

    if activity in splits:
        split, split_source = splits[activity], "activities.txt"
    else:
        split, split_source = fallback_split(activity, seed, fractions), "seeded_fallback"

    # Files: instance-specific (annotation tree) first, then the activity definitions.
    candidates_dirs = ([sample_dir.parent] if sample_dir else []) + [root / DEFINITIONS / activity]
    bddl_file = next((d / f"problem{variant_index}.bddl" for d in candidates_dirs
                      if (d / f"problem{variant_index}.bddl").is_file()), None)
    task_file = next((d / f"task_description_{variant_index}.txt" for d in candidates_dirs
                      if (d / f"task_description_{variant_index}.txt").is_file()), None)

    task = task_file.read_text(encoding="utf-8", errors="replace").strip() if task_file else ""
    if not task:
        problems.append(f"no task description: expected task_description_{variant_index}.txt "
                        f"in {', '.join(str(d) for d in candidates_dirs)}")
    bddl_text, bddl_ok = _read_bddl(root, bddl_file, variant_index, candidates_dirs, problems,
                                    warnings)
    frames = _read_frames(root, sample_dir, problems)
    gold_1, gold_2, gpt_plan, gpt_ok, gem_plan, gem_ok = _instance_plans(record or {},
                                                                         sample_dir, problems)

    return {
        "sample_id": sample_id,
        "split": split,
        "split_source": split_source,
        "scene": scene,
        "activity": activity,
        "variant": variant_name(variant_index),
        "variant_index": variant_index,
        "task": task,
        "frames": frames,
        "gold_1": gold_1,
        "gold_2": gold_2,
        "gpt4v_plan": gpt_plan,
        "gpt4v_correct": gpt_ok,
        "gemini_plan": gem_plan,
        "gemini_correct": gem_ok,
        "bddl_path": bddl_file.relative_to(root).as_posix() if bddl_file else None,
        "bddl": bddl_text,
        "bddl_ok": bddl_ok,
        "sources": sources,
        "warnings": warnings,
        "problems": problems,
        "dataset": "actplan1k",
        "meta_json": None,
    }


def _read_bddl(root: Path, bddl_file: Path | None, variant_index: int,
               candidates_dirs: list[Path], problems: list[str],
               warnings: list[str]) -> tuple[str, bool]:
    """(BDDL text, whether it parses); a missing or malformed problem is added to
    ``problems``, the parser's warnings to ``warnings``."""
    bddl_text, bddl_ok = "", False
    if bddl_file is None:
        problems.append(f"no BDDL problem: expected problem{variant_index}.bddl in "
                        f"{', '.join(str(d) for d in candidates_dirs)}")
    else:
        bddl_text = bddl_file.read_text(encoding="utf-8", errors="replace")
        try:
            parsed = parse_problem(bddl_text, source=bddl_file.relative_to(root).as_posix())
            bddl_ok = True
            warnings.extend(parsed.warnings)
        except BddlError as exc:
            problems.append(f"malformed BDDL: {exc}")
    return bddl_text, bddl_ok


def _read_frames(root: Path, sample_dir: Path | None, problems: list[str]) -> list[str]:
    """The sample folder's readable frames (root-relative, sorted); each unreadable one is
    added to ``problems`` and dropped."""
    frames: list[str] = []
    if sample_dir is not None:
        for frame in sorted(p for p in sample_dir.iterdir()
                            if p.suffix.lower() in FRAME_SUFFIXES):
            reason = _frame_ok(frame)
            rel = frame.relative_to(root).as_posix()
            if reason is None:
                frames.append(rel)
            else:
                problems.append(f"frame {rel}: unreadable image ({reason}); dropped")
    return frames


def _instance_plans(record: dict, sample_dir: Path | None, problems: list[str]) -> tuple:
    """(gold_1, gold_2, gpt plan, its label, gemini plan, its label): the jsonl record's,
    then the annotation tree's plan files for what the record lacks; a label's problem is
    added to ``problems``."""
    gold_1 = _first_plan(record.get("gold_gpt"))
    gold_2 = _first_plan(record.get("gold_gemini"))
    gpt_plan, gpt_ok, gpt_problem = _labelled_plan(record, "gpt")
    gem_plan, gem_ok, gem_problem = _labelled_plan(record, "gemini")
    problems.extend(p for p in (gpt_problem, gem_problem) if p)
    if sample_dir is not None:
        gold_1 = gold_1 or _read_plan_file(sample_dir / "plan_gold_1.txt")
        gold_2 = gold_2 or _read_plan_file(sample_dir / "plan_gold_2.txt")
        gpt_plan = gpt_plan or _read_plan_file(sample_dir / "plan_gpt-4v.txt")
        gem_plan = gem_plan or _read_plan_file(sample_dir / "plan_gemini.txt")
    return gold_1, gold_2, gpt_plan, gpt_ok, gem_plan, gem_ok
