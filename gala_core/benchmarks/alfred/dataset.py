"""ALFRED adapter: one ``samples.parquet`` row per task trial of a ``json_2.1.0`` tree.

ALFRED (Shridhar et al., CVPR 2020) is the GaLa paper's second benchmark. The release lays
trajectories out as ``json_2.1.0/<split>/<task folder>/<trial>/traj_data.json``; scene layouts
sit in ``layouts/FloorPlan<N>-objects.json`` (object types present) and
``layouts/FloorPlan<N>-openable.json`` (receptacle id -> agent standing pose). The same code
reads the trimmed copy in ``../shared/alfred`` and the full release.

Mapping onto the samples columns (``dataset`` = ``alfred``):

- ``split``: the folder (train -> train, valid_seen -> val, valid_unseen -> test); the test
  folders of the release ship no plans and are skipped.
- ``task``: the paper's L = {l_goal, l_1, ..., l_m}: the goal sentence of one annotation
  (``dataset.annotation``), then its step instructions when ``dataset.step_instructions``.
- ``gold_1``: ``plan.high_pddl``'s ``discrete_action`` as ``Action(arg, arg)`` steps, NoOp
  dropped: the format a predictions file uses. ``gold_2`` and the shipped model plans are empty.
- ``meta_json``: what the symbolic executor and the scene builder need, and nothing from the
  gold plan (its ``planner_action`` object ids would leak the answer): task_type,
  pddl_params, the scene (object poses, toggles, dirty_and_empty, agent start pose) and the
  scene layout (receptacle ids with standing poses, object types present).

A malformed trajectory (unreadable JSON, missing fields, no layout for its scene) is recorded
in ``problems`` and never stops the stage.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core.errors import DatasetError

JSON_DIR = "json_2.1.0"
LAYOUTS = "layouts"
# Release folder -> benchmark split. tests_seen / tests_unseen have no plans and are skipped.
SPLIT_FOLDERS = {"train": "train", "valid_seen": "val", "valid_unseen": "test"}
DATASET_NAME = "alfred"
# The high-level actions of ALFRED's expert plans (plan.high_pddl[].discrete_action).
ACTIONS = ("GotoLocation", "PickupObject", "PutObject", "OpenObject", "CloseObject",
           "ToggleObject", "SliceObject", "CleanObject", "HeatObject", "CoolObject")


def json_dir(root: str | Path) -> Path | None:
    """The ``json_2.1.0`` folder of an ALFRED tree (``root`` itself or below it), else None."""
    root = Path(root)
    for candidate in (root / JSON_DIR, root):
        if candidate.is_dir() and any((candidate / f).is_dir() for f in SPLIT_FOLDERS):
            if next(candidate.glob("*/*/*/traj_data.json"), None) is not None:
                return candidate
    return None


def is_alfred_root(root: str | Path) -> bool:
    """True when ``root`` is laid out as an ALFRED release (``gala evaluate`` dispatches on it)."""
    return json_dir(root) is not None


def layouts_dir(root: Path, jdir: Path) -> Path:
    for candidate in (root / LAYOUTS, jdir.parent / LAYOUTS, jdir / LAYOUTS):
        if candidate.is_dir():
            return candidate
    return root / LAYOUTS


def format_step(action: str, args: list[str]) -> str:
    return f"{action}({', '.join(args)})"


def gold_steps(high_pddl: list[dict]) -> list[str]:
    """``discrete_action`` steps as text, NoOp dropped."""
    steps = []
    for entry in high_pddl:
        action = entry["discrete_action"]["action"]
        if action == "NoOp":
            continue
        steps.append(format_step(action, [str(a) for a in entry["discrete_action"]["args"]]))
    return steps


def task_text(annotation: dict, step_instructions: bool) -> str:
    goal = " ".join(str(annotation.get("task_desc", "")).split())
    if not step_instructions:
        return goal
    steps = [" ".join(str(d).split()) for d in annotation.get("high_descs", [])]
    return "\n".join([goal] + [f"Step {i}: {d}" for i, d in enumerate(steps, 1)])


class _Layouts:
    """Per-scene layout files, read once each."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.cache: dict[int, tuple[dict | None, list | None, list[str]]] = {}

    def get(self, scene_num: int) -> tuple[dict | None, list | None, list[str]]:
        if scene_num not in self.cache:
            problems: list[str] = []
            loaded: list[Any] = []
            for suffix, kind in (("openable", dict), ("objects", list)):
                path = self.folder / f"FloorPlan{scene_num}-{suffix}.json"
                try:
                    value = json.loads(path.read_text(encoding="utf-8"))
                    if not isinstance(value, kind):
                        raise ValueError(f"expected a JSON {kind.__name__}")
                except FileNotFoundError:
                    problems.append(f"layout {path.name} not found in {self.folder}")
                    value = None
                except ValueError as exc:
                    problems.append(f"layout {path.name} unreadable ({exc})")
                    value = None
                loaded.append(value)
            self.cache[scene_num] = (loaded[0], loaded[1], problems)
        return self.cache[scene_num]


def _empty_row(sample_id: str, split: str) -> dict[str, Any]:
    return {"sample_id": sample_id, "split": split, "split_source": "folder", "scene": "",
            "activity": "", "variant": "normal", "variant_index": 0, "task": "", "frames": [],
            "gold_1": [], "gold_2": [], "gpt4v_plan": [], "gpt4v_correct": None,
            "gemini_plan": [], "gemini_correct": None, "bddl_path": None, "bddl": "",
            "bddl_ok": False, "sources": ["traj_data"], "warnings": [], "problems": [],
            "dataset": DATASET_NAME, "meta_json": None}


def read_trial(path: Path, root: Path, split: str, layouts: _Layouts, annotation: int,
               step_instructions: bool) -> dict[str, Any]:
    """One samples row for ``<split>/<task folder>/<trial>/traj_data.json``."""
    task_folder, trial = path.parent.parent.name, path.parent.name
    row = _empty_row(f"{path.parent.parent.parent.name}/{task_folder}/{trial}", split)
    # The task folder is <task_type>-<Object>-<MRecep>-<Recep>-<scene>: the activity is the
    # goal specification without the scene, so one activity spans several scenes.
    row["activity"] = task_folder.rsplit("-", 1)[0]
    try:
        traj = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(traj, dict):
            raise ValueError("top level is not a JSON object")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        row["problems"].append(f"{path.relative_to(root).as_posix()}: unreadable ({exc})")
        return row
    try:
        scene = traj["scene"]
        anns = traj["turk_annotations"]["anns"]
        high_pddl = traj["plan"]["high_pddl"]
        meta = {"task_id": traj.get("task_id"), "task_type": traj["task_type"],
                "pddl_params": traj["pddl_params"], "trial": trial,
                "traj_path": path.relative_to(root).as_posix(),
                "scene_num": int(scene["scene_num"]), "floor_plan": scene["floor_plan"],
                "object_poses": [{"name": p["objectName"], "x": p["position"]["x"],
                                  "y": p["position"]["y"], "z": p["position"]["z"]}
                                 for p in scene["object_poses"]],
                "object_toggles": scene.get("object_toggles") or [],
                "dirty_and_empty": bool(scene.get("dirty_and_empty", False)),
                "init_action": scene.get("init_action") or {}}
        row["gold_1"] = gold_steps(high_pddl)
    except (KeyError, TypeError, ValueError) as exc:
        row["problems"].append(f"{path.relative_to(root).as_posix()}: missing or malformed "
                               f"field {exc}")
        return row
    row["scene"] = meta["floor_plan"]
    if not anns:
        row["problems"].append("no turk annotation (goal sentence)")
    else:
        k = annotation if annotation < len(anns) else 0
        if k != annotation:
            row["warnings"].append(f"annotation {annotation} missing; used annotation 0")
        row["task"] = task_text(anns[k], step_instructions)
        meta["annotation"] = k
    receptacles, types, layout_problems = layouts.get(meta["scene_num"])
    row["problems"].extend(layout_problems)
    meta["receptacles"] = receptacles or {}
    meta["scene_types"] = types or []
    if not row["gold_1"]:
        row["problems"].append("empty expert plan")
    row["meta_json"] = json.dumps(meta, sort_keys=True, separators=(",", ":"))
    return row


def load_instances(root: str | Path, *, step_instructions: bool = False, annotation: int = 0,
                   progress: bool = True, **_ignored) -> tuple[list[dict], list[str]]:
    """(samples rows sorted by sample_id, dataset-level notes) for an ALFRED tree."""
    root = Path(root)
    if not root.exists():
        raise DatasetError("dataset root not found (set dataset.root)", path=root)
    jdir = json_dir(root)
    if jdir is None:
        raise DatasetError(f"no ALFRED trajectories found: expected {JSON_DIR}/<split>/<task>/"
                           "<trial>/traj_data.json", path=root)
    if annotation < 0:
        raise DatasetError(f"dataset.annotation must be >= 0, got {annotation}", path=root)
    layouts = _Layouts(layouts_dir(root, jdir))
    notes = [f"{jdir / f}: no plans in the release; skipped"
             for f in ("tests_seen", "tests_unseen") if (jdir / f).is_dir()]
    paths = [(SPLIT_FOLDERS[folder], p) for folder in SPLIT_FOLDERS
             for p in sorted((jdir / folder).glob("*/*/traj_data.json"))]
    rows = [read_trial(p, root, split, layouts, annotation, step_instructions)
            for split, p in tqdm(paths, desc="prepare[alfred]", unit="trial",
                                 disable=not progress)]
    rows.sort(key=lambda r: r["sample_id"])
    return rows, notes


def meta(sample: dict) -> dict | None:
    """The parsed ``meta_json`` of an ALFRED samples row (None when the trial was unreadable)."""
    text = sample.get("meta_json")
    return json.loads(text) if text else None


# AI2-THOR numbers its FloorPlans by room type: the hundreds give the room, 1-30 each
# (1-30 kitchens, 201-230 living rooms, 301-330 bedrooms, 401-430 bathrooms). Room names are the
# area-label taxonomy's (``area_label.taxonomy``: living_room -> "living room").
FLOORPLAN_ROOMS = {0: "kitchen", 2: "living_room", 3: "bedroom", 4: "bathroom"}
FLOORPLANS_PER_ROOM = 30


def scene_room(scene_num: int) -> str | None:
    """The room of AI2-THOR's ``FloorPlan<scene_num>`` (None outside the four numbered ranges)."""
    hundreds, index = divmod(int(scene_num), 100)
    if 1 <= index <= FLOORPLANS_PER_ROOM:
        return FLOORPLAN_ROOMS.get(hundreds)
    return None


def area_truth(sample: dict) -> str | None:
    """The reference room of every object of an ALFRED trial: its scene's FloorPlan room
    (an AI2-THOR scene is one room), or None when the trial is unreadable."""
    m = meta(sample)
    return scene_room(m["scene_num"]) if m and "scene_num" in m else None
