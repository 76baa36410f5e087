"""ALFRED for Step 3: its plans in the planner's verbs and back, the scene a plan may name, and
the executor as the verifier on the perceived scene.

The planners write the project's canonical verbs (``gala_core.data.plans.VERB_TABLE``) over
*mentions* of the perceived scene (``counter_top``, ``butter_knife``); ALFRED's plans are its ten
high-level actions over type keys (``GotoLocation(countertop)``). The two are in one-to-one
correspondence (:data:`TO_CANONICAL`), so sft-build writes the expert plan as canonical steps
whose arguments are the scene's own mentions, and predict writes every plan back in ALFRED's
form before it is scored: ``from_canonical(to_canonical(gold)) == gold`` for every trial.

What a plan may name is the perceived scene: every detected object and receptacle, plus the
scene's fixtures without a position (StoveBurner, DeskLamp, ...), which the layout lists but
detect leaves out of the geometric hypergraph (a look-at task toggles a desk lamp).
"""

from __future__ import annotations

import json
from typing import Any

from gala_core.benchmarks.alfred.executor import AlfredConfig, execute_plan
from gala_core.benchmarks.alfred.scene import readable, scene_things, type_key
from gala_core.data.plans import parse_step

# ALFRED high-level action -> canonical verb of the verb table (the planner's vocabulary).
TO_CANONICAL = {"GotoLocation": "walk_to", "PickupObject": "grab", "PutObject": "place_inside",
                "OpenObject": "open", "CloseObject": "close", "ToggleObject": "switch_on",
                "SliceObject": "slice", "CleanObject": "clean", "HeatObject": "cook",
                "CoolObject": "freeze"}
# canonical verb -> ALFRED action; ToggleObject flips, so switch_off is a toggle too, and any
# placement verb is ALFRED's one PutObject.
FROM_CANONICAL = {**{v: k for k, v in TO_CANONICAL.items()}, "switch_off": "ToggleObject",
                  "place_on_top": "PutObject"}
_ACTION_OF_KEY = {type_key(a): a for a in TO_CANONICAL}


def mention_text(type_: str) -> str:
    """The planner's mention of an AI2-THOR type: ``CounterTop`` -> ``counter_top`` (what the
    tiny planner's scene mentions are made of: the object label, spaces as underscores)."""
    return "_".join(readable(type_).split())


def _parts(step: str) -> tuple[str, list[str]] | None:
    text = step.strip()
    if "(" not in text or not text.endswith(")"):
        return None
    head, inner = text[:-1].split("(", 1)
    return head.strip(), [a.strip() for a in inner.split(",") if a.strip()]


def to_canonical(plan: list[str], meta: dict) -> list[str]:
    """ALFRED steps -> canonical steps over the scene's mentions (``GotoLocation(countertop)``
    -> ``walk_to(counter_top)``); an argument the scene has no type for is kept as written."""
    names = {t.key: mention_text(t.type) for t in scene_things(meta)}
    out = []
    for step in plan:
        parts = _parts(step)
        action = _ACTION_OF_KEY.get(type_key(parts[0])) if parts else None
        if action is None:
            out.append(step)
            continue
        args = [names.get(type_key(a), a) for a in parts[1]]
        out.append(f"{TO_CANONICAL[action]}({', '.join(args)})")
    return out


def from_canonical(plan: list[str]) -> list[str]:
    """Canonical steps -> ALFRED's (``walk_to(counter_top)`` -> ``GotoLocation(countertop)``);
    a step whose verb has no ALFRED action is kept as written, so that it is scored (it fails)."""
    out = []
    for step in plan:
        parsed = parse_step(step)
        action = FROM_CANONICAL.get(parsed.verb) if parsed.known else None
        if action is None:
            out.append(step)
            continue
        out.append(f"{action}({', '.join(type_key(a) for a in parsed.args)})")
    return out


def planner_inputs(sample: dict, objects: list[dict], target: str) -> tuple[dict, list[dict]]:
    """What sft-build makes a record of, for an ALFRED sample: the sample with its ``target``
    plan in canonical steps, and the objects a plan may name: one detected instance per type,
    in detection order, then the scene's fixtures without a position (whose id is their type,
    as in the executor).

    One instance per type because ALFRED's plans and executor are type level (which of four
    cabinets a step binds is the executor's beam search); per-instance mentions
    (``cabinet_3``) would be names the executor does not know, and they triple the mentions of
    a kitchen. Instances of a type share their states in ALFRED (affordances, closed, on/off,
    dirty are per type), so the mention's G_k attributes lose nothing but the other
    instances' areas.
    """
    meta = json.loads(sample["meta_json"]) if sample.get("meta_json") else {}
    sample = {**sample, target: to_canonical(list(sample[target] or []), meta)}
    named, labels = [], set()
    for o in objects:
        if o["label"] not in labels:
            labels.add(o["label"])
            named.append(o)
    ids = {o["object_id"] for o in objects}
    for thing in scene_things(meta):
        if thing.kind == "fixture" and thing.id not in ids:
            named.append({"object_id": thing.id, "label": readable(thing.type)})
    return sample, named


def perceived_meta(record: dict, objects: list[dict]) -> dict:
    """An executor scene (``meta_json``'s shape) from what was perceived alone: detected objects
    (pickupable ones are movable, the rest receptacles, at their detected positions) and the
    record's fixtures. No task type, goal or gold plan: the verifier can only count executable
    steps."""
    poses, receptacles, toggles = [], {}, []
    types = []
    for o in objects:
        type_ = o.get("category") or "".join(w.capitalize() for w in o["label"].split())
        types.append(type_)
        # objects rows: x, y = THOR's floor plane (x, z), z = height (THOR y)
        if "pickupable" in (o["attributes"] or []):
            poses.append({"name": type_, "x": o["x"], "y": o["z"], "z": o["y"]})
        else:
            receptacles[o["object_id"]] = None
        if "on" in (o["attributes"] or []):
            toggles.append({"objectType": type_, "isOn": True})
    known = {o["object_id"] for o in objects}
    fixtures = [i for i in record["object_ids"] if i not in known]
    return {"object_poses": poses, "receptacles": receptacles, "object_toggles": toggles,
            "scene_types": sorted(set(types) | set(fixtures)), "dirty_and_empty": False,
            "init_action": {}}


def perceived_exec(meta: dict, plan: list[str], cfg: AlfredConfig) -> float:
    """Share of an ALFRED plan's steps the executor runs on a perceived scene (0 when empty)."""
    if not plan:
        return 0.0
    result = execute_plan(meta, plan, cfg)
    return sum(result.executable) / len(result.executable) if result.executable else 0.0


def select_candidate(candidates: list[tuple[list[str], float]], meta: dict,
                     cfg: AlfredConfig) -> tuple[int, list[float]]:
    """Index of the most executable (ALFRED plan, mean log-prob) candidate on the perceived
    scene, and every candidate's Exec; ties go to the higher log-prob, then the earlier one
    (greedy first), as :func:`gala_core.planning.decoding.select_candidate` does."""
    scores = [perceived_exec(meta, plan, cfg) for plan, _ in candidates]
    best = max(range(len(candidates)), key=lambda i: (scores[i], candidates[i][1], -i))
    return best, scores


def goal_sentence(task: str) -> str:
    """The goal sentence of an ALFRED task text (its first line; the step instructions follow,
    one ``Step i:`` line each, when ``dataset.step_instructions`` is on)."""
    return (task or "").split("\n", 1)[0].strip()


def executor_config(params: dict[str, Any]) -> AlfredConfig:
    """The evaluate stage's executor settings (``benchmarks.alfred.executor``), so that the
    verifier and the scoring apply the same rules."""
    return AlfredConfig.from_dict((params.get("dataset") or {}).get("executor"))


# ------------------------------------------------------------------------- what goes wrong

# First failing step's reason (executor wording) -> cause, first match wins.
_STEP_CAUSES = (
    ("no such object in this scene", "step names an object the scene lacks"),
    ("hand full", "pick up with the hand full"),
    ("not holding anything", "put without holding anything"),
    ("holding ", "put / heat / cool / clean of an object not in hand"),
    ("needs the agent at", "heat / cool / clean away from the appliance"),
    ("needs the ", "heat / cool / clean of an object not in hand"),
    ("slicing needs", "slice without a knife in hand"),
    ("no unsliced", "slice of nothing sliceable here"),
    ("within reach", "object or appliance out of reach"),
    (" here (agent at", "put / open at a receptacle the agent is not at"),
    ("cannot hold", "receptacle cannot hold the object"),
    ("cannot be", "action the object does not afford"),
    ("is not a receptacle", "put into a non-receptacle"),
    ("takes ", "wrong number of arguments"),
    ("unknown action", "unknown action"),
)


def failure_cause(meta: dict, plan: list[str], row: dict) -> str | None:
    """Why an ALFRED plan misses its goal (None when it reaches it), for the planner report.

    A plan with a failing step is classed by the executor's first failure reason; a plan
    whose every step executes by what of the goal (``pddl_params``) it gets wrong: the object,
    the state change (clean / heat / cool / slice), the receptacle, the lamp.
    """
    from gala_core.benchmarks.alfred.executor import parse_step as alfred_step

    if row.get("excluded") or row.get("corr") == 1:
        return None
    reason = row.get("first_failure_reason")
    if reason:
        for needle, cause in _STEP_CAUSES:
            if needle in reason:
                return f"step fails: {cause}"
        return f"step fails: {reason}"
    p = meta.get("pddl_params") or {}
    task_type = meta.get("task_type", "")
    steps = [alfred_step(s)[:2] for s in plan]
    picked = {args[0] for a, args in steps if a == "PickupObject" and args}
    put_in = {args[1] for a, args in steps if a == "PutObject" and len(args) == 2}
    actions = {a for a, _ in steps}
    target, parent = type_key(str(p.get("object_target", ""))), type_key(str(p.get("parent_target", "")))
    if target not in picked:
        return "executes; wrong object (never picks up the goal's object)"
    state_action = {"pick_clean_then_place_in_recep": "CleanObject",
                    "pick_heat_then_place_in_recep": "HeatObject",
                    "pick_cool_then_place_in_recep": "CoolObject"}.get(task_type)
    if state_action and state_action not in actions:
        return "executes; misses the clean / heat / cool step"
    if p.get("object_sliced") and "SliceObject" not in actions:
        return "executes; misses the slice step"
    if task_type == "look_at_obj_in_light":
        return "executes; wrong lamp or not at it"
    mrecep = type_key(str(p.get("mrecep_target", "")))
    if mrecep and mrecep not in put_in:
        return "executes; misses the movable receptacle"
    if parent not in put_in:
        return "executes; wrong receptacle"
    if task_type == "pick_two_obj_and_place":
        return "executes; second object missing or elsewhere"
    return "executes; right objects, goal unmet (order or binding)"


def failure_causes(samples: list[dict], plans: dict[str, list[str]], rows: list[dict]) -> dict:
    """Per-cause count of the plans that miss their goal, most frequent first."""
    by_id = {s["sample_id"]: s for s in samples}
    counts: dict[str, int] = {}
    for row in rows:
        sample = by_id.get(row["sample_id"])
        if sample is None or not sample.get("meta_json"):
            continue
        cause = failure_cause(json.loads(sample["meta_json"]), plans.get(row["sample_id"]) or [],
                              row)
        if cause:
            counts[cause] = counts.get(cause, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
