"""Schemas of every Parquet artifact the pipeline writes.

One place defines each artifact's columns, types and meaning; writers validate against it
(:func:`gala_core.data.io.write_table`) and ``gala inspect`` prints it. Column docs live in the
field metadata (``doc``) so that they travel inside the Parquet file too.
"""

from __future__ import annotations

import pyarrow as pa


def _f(name: str, type_: pa.DataType, doc: str, nullable: bool = False) -> pa.Field:
    return pa.field(name, type_, nullable=nullable, metadata={"doc": doc})


_str_list = pa.list_(pa.string())
_plan = pa.list_(pa.string())  # a plan: one string per step, "verb(arg, arg)"

SAMPLES = pa.schema(
    [
        _f("sample_id", pa.string(), "stable id from the instance path: scene/activity/variant/sample_k"),
        _f("split", pa.string(), "train | val | test: the benchmark's activity-level split "
           "(activities.txt), or a seeded fallback when the activity is not listed"),
        _f("split_source", pa.string(), "'activities.txt' or 'seeded_fallback'"),
        _f("scene", pa.string(), "iGibson scene, e.g. Beechwood_0_int"),
        _f("activity", pa.string(), "activity name, e.g. assembling_gift_baskets"),
        _f("variant", pa.string(), "normal | counterfactual"),
        _f("variant_index", pa.int32(), "the <variant> number of the path: 0 normal, >=1 counterfactual"),
        _f("task", pa.string(), "natural-language task description given to the planner"),
        _f("frames", _str_list, "readable frames, paths relative to dataset.root (may be empty)"),
        _f("gold_1", _plan, "gold plan, first annotation style (jsonl gold_gpt / plan_gold_1.txt)"),
        _f("gold_2", _plan, "gold plan, second annotation style (jsonl gold_gemini / plan_gold_2.txt)"),
        _f("gpt4v_plan", _plan, "GPT-4V plan shipped with the dataset (empty when absent)"),
        _f("gpt4v_correct", pa.bool_(), "human judgement of gpt4v_plan (null when absent)", True),
        _f("gemini_plan", _plan, "Gemini-Pro-1.5 plan shipped with the dataset (empty when absent)"),
        _f("gemini_correct", pa.bool_(), "human judgement of gemini_plan (null when absent)", True),
        _f("bddl_path", pa.string(), "BDDL problem file relative to dataset.root (null when missing)", True),
        _f("bddl", pa.string(), "text of the BDDL problem (empty when missing)"),
        _f("bddl_ok", pa.bool_(), "the BDDL problem parsed (after recorded repairs); false "
           "excludes an ActPlan-1K instance from scene-graph detection and evaluation (always "
           "false for ALFRED, which has no BDDL: its samples are routed by 'dataset')"),
        _f("sources", _str_list, "which layouts described this instance: jsonl, annotation"),
        _f("warnings", _str_list, "unambiguous repairs applied while reading the instance"),
        _f("problems", _str_list, "why the instance is malformed and excluded downstream; "
           "empty when nothing is wrong"),
        _f("dataset", pa.string(), "adapter that wrote the row: actplan1k | alfred | demo (null in "
           "artifacts written before the column existed: actplan1k)", True),
        _f("meta_json", pa.string(), "dataset-specific fields as JSON, null when none. ALFRED: "
           "task_type, pddl_params, trial, traj_path, annotation, scene_num, floor_plan, "
           "object_poses [{name, x, y, z}], object_toggles, dirty_and_empty, init_action, "
           "receptacles {receptacle id: [stand x, stand z, rotation, horizon]}, scene_types; "
           "nothing from the gold plan", True),
    ]
)

OBJECTS = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("object_id", pa.string(), "BDDL instance name (cookie.n.01_1) or detector id (label#k)"),
        _f("label", pa.string(), "readable class name, e.g. 'cookie'"),
        _f("category", pa.string(), "BDDL category (cookie.n.01) when known", True),
        _f("attributes", _str_list, "state predicates (burnt, stained, open, ...) and relations "
           "as text ('ontop table.n.02_1'); negated states as 'not open'"),
        _f("frame", pa.string(), "frame the object was seen in (null for scene-graph objects)", True),
        _f("bbox", pa.list_(pa.float64(), 4), "x1, y1, x2, y2 in pixels (null without an image)", True),
        _f("x", pa.float64(), "position used for clustering: box centre or scene-graph layout"),
        _f("y", pa.float64(), "position used for clustering: box centre or scene-graph layout"),
        _f("z", pa.float64(), "height in metres when the position is 3-D (ALFRED: x, y are "
           "AI2-THOR's floor-plane x, z and this is THOR's y); null for 2-D positions", True),
        _f("score", pa.float64(), "detector confidence (1.0 for scene-graph objects)"),
        _f("backend", pa.string(), "scene_graph | ultralytics"),
    ]
)

DETECT_REPORT = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("n_objects", pa.int32(), "objects detected for the sample"),
        _f("problems", _str_list, "per-sample problems (excluded instance, unreadable frame, ...)"),
    ]
)

HYPEREDGES = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("hyperedge_id", pa.string(), "<sample_id>#e<k>, k in order of first member"),
        _f("cluster", pa.int32(), "DBSCAN cluster index within the sample (-1 for a noise singleton)"),
        _f("size", pa.int32(), "number of member objects"),
        _f("centroid_x", pa.float64(), "mean x of the members"),
        _f("centroid_y", pa.float64(), "mean y of the members"),
        _f("centroid_z", pa.float64(), "mean z of the members (null for 2-D positions)", True),
        _f("member_ids", _str_list, "objects.object_id of the members, in object order"),
        _f("member_labels", _str_list, "objects.label of the members, in object order"),
        _f("is_noise", pa.bool_(), "true for a singleton made from a DBSCAN noise point"),
    ]
)

INCIDENCE = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("object_id", pa.string(), "objects.object_id (row i of H)"),
        _f("hyperedge_id", pa.string(), "hyperedges.hyperedge_id (column j of H)"),
        _f("weight", pa.float64(), "H[i, j]; only non-zero entries are stored (sparse COO)"),
    ]
)

# ---------------------------------------------------------------- Step 1: semantics of the scene

AREAS = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("hyperedge_id", pa.string(), "hyperedges.hyperedge_id"),
        _f("area_label", pa.string(), "z_i = M(L_i; P): the area the members' labels describe "
           "(a taxonomy entry, or free text with area_label.free_text); null when unparsable", True),
        _f("confidence", pa.float64(), "labeller confidence in [0, 1] (softmax over the taxonomy "
           "for the embedding backend: computed in float64 and rounded to 6 decimals, the "
           "same bytes under every CPU kernel family)", True),
        _f("backend", pa.string(), "embedding | llm | rule (a benchmark's fixed rule: "
           "ALFRED has no variants, r = 0)"),
        _f("prompt", pa.string(), "the prompt P filled with the members' labels (llm backend)", True),
        _f("raw_output", pa.string(), "the model's raw generation (llm backend)", True),
        _f("problem", pa.string(), "why no label was produced (e.g. unparsable output after a "
           "retry); null when fine", True),
    ]
)

ATTRIBUTE_SCORES = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("object_id", pa.string(), "objects.object_id"),
        _f("attribute", pa.string(), "one element of objects.attributes, exactly as detect wrote it"),
        _f("r", pa.float64(), "counterfactual score r_j in [0, 1]: near 0 normal, near 1 "
           "counterfactual, rounded to 6 decimals (embedding backend: computed in float64, "
           "the same bytes under every CPU kernel family); null when unparsable", True),
        _f("backend", pa.string(), "embedding | llm | rule (a benchmark's fixed rule: "
           "ALFRED has no variants, r = 0)"),
        _f("problem", pa.string(), "why no score was produced; null when fine", True),
    ]
)

# ------------------------------------------------------ Step 2: hypergraph knowledge G_k (TriCL)

KNOWLEDGE = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("hypergraph_xml", pa.string(), "Step 1's labelled hypergraph as XML (areas -> objects "
           "-> attributes, counterfactual flags), before TriCL refinement"),
        _f("knowledge_xml", pa.string(), "the refined hypergraph knowledge G_k as XML, same shape"),
        _f("n_areas", pa.int32(), "areas in G_k after merging"),
        _f("n_moved", pa.int32(), "nodes moved to a better-scoring area by the refinement"),
        _f("n_merged", pa.int32(), "areas merged into another by the refinement"),
        # what TriCL learned of each object, aligned with object_ids (the tiny planner's input)
        _f("object_ids", _str_list, "objects.object_id of the instance, in detection order"),
        _f("object_areas", pa.list_(pa.string()), "the G_k area each object is in (None: none)"),
        _f("membership", pa.list_(pa.float32()), "D(z_i, y_j): the object's best membership "
           "score over the hyperedges its G_k area joins"),
        _f("preferred_area", pa.list_(pa.string()), "the other G_k area D scores higher, where "
           "there is one (None otherwise)"),
        _f("preferred_score", pa.list_(pa.float32()), "D's score of preferred_area (None: none)"),
        _f("node_features", pa.list_(pa.list_(pa.float32())), "w_i projected by a PCA fitted on "
           "the fit split (tricl.planner_dim wide)"),
        _f("area_features", pa.list_(pa.list_(pa.float32())), "the mean projected d_j of the "
           "hyperedges the object's G_k area joins (tricl.planner_dim wide)"),
    ]
)

def node_embeddings_schema(dim: int = 512, text_dim: int = 384) -> pa.Schema:
    """tricl-encode's node embeddings; widths follow tricl.hidden_dim and the text encoder."""
    return pa.schema(
        [
            _f("sample_id", pa.string(), "samples.sample_id"),
            _f("object_id", pa.string(), "objects.object_id (node i)"),
            _f("split", pa.string(), "samples.split (TriCL trains on tricl.train_splits only)"),
            _f("text", pa.string(), "node text c_i: label and attributes, counterfactual "
               "flags from r (templates tricl.texts)"),
            _f("text_emb", pa.list_(pa.float32(), text_dim), "E_θ(c_i), the frozen text "
               "encoder's embedding (the probe's raw-text baseline)"),
            _f("node_emb", pa.list_(pa.float32(), dim), "w_i: TriCL encoder output on the "
               "unmasked hypergraph"),
        ]
    )


def hyperedge_embeddings_schema(dim: int = 512, text_dim: int = 384) -> pa.Schema:
    """tricl-encode's hyperedge embeddings."""
    return pa.schema(
        [
            _f("sample_id", pa.string(), "samples.sample_id"),
            _f("hyperedge_id", pa.string(), "hyperedges.hyperedge_id (hyperedge j)"),
            _f("area_label", pa.string(), "areas.area_label (null when missing)", True),
            _f("text", pa.string(), "hyperedge text z_j (template tricl.texts.hyperedge)"),
            _f("text_emb", pa.list_(pa.float32(), text_dim), "E_θ(z_j)"),
            _f("hyperedge_emb", pa.list_(pa.float32(), dim), "d_j: TriCL encoder output on "
               "the unmasked hypergraph"),
        ]
    )


NODE_EMBEDDINGS = node_embeddings_schema()
HYPEREDGE_EMBEDDINGS = hyperedge_embeddings_schema()

MEMBERSHIP = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("object_id", pa.string(), "objects.object_id (node i)"),
        _f("hyperedge_id", pa.string(), "hyperedges.hyperedge_id (hyperedge j), every "
           "hyperedge of the sample"),
        _f("member", pa.bool_(), "H[i, j] != 0: i is in j before refinement"),
        _f("score", pa.float32(), "D(g_φ(w_i), g_ψ(d_j)) in (0, 1): the trained "
           "discriminator's membership score"),
    ]
)


# ------------------------------------------------------------ Step 3: the planner (SFT, predict)

SFT_RECORDS = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("split", pa.string(), "samples.split"),
        _f("variant", pa.string(), "normal | counterfactual"),
        _f("activity", pa.string(), "samples.activity"),
        _f("task", pa.string(), "task description in the prompt (truncated when over budget)"),
        _f("frames", _str_list, "frames of the prompt, relative to dataset.root (one <image> each)"),
        _f("knowledge", pa.string(), "sft.knowledge: none | hypergraph | refined"),
        _f("knowledge_xml", pa.string(), "G_k as XML in the prompt (empty for none; trailing "
           "objects dropped when truncated)"),
        _f("object_ids", _str_list, "objects.object_id of the perceived scene, in detection order"),
        _f("object_labels", _str_list, "objects.label, aligned with object_ids"),
        _f("prompt", pa.string(), "human turn: <image> per frame, task, G_k (InternVL chat format)"),
        _f("target", pa.string(), "gpt turn: optional hypergraph CoT line, then one step per line"),
        _f("target_plan", _plan, "the gold plan of the target, one step per element"),
        _f("n_tokens", pa.int32(), "prompt + target tokens (sft.tokenizer, or the word-piece "
           "estimate), images counted as sft.image_tokens each"),
        _f("truncated", pa.bool_(), "the record was over sft.max_context_tokens and was cut"),
        _f("problems", _str_list, "per-record problems (unparsable G_k, no gold plan, truncated)"),
        # TriCL's outputs per perceived object, aligned with object_ids (sft.knowledge: refined;
        # empty otherwise; None for an object without a TriCL node): the tiny planner's input
        _f("tricl_membership", pa.list_(pa.float32()), "knowledge.membership of the object"),
        _f("tricl_preferred", pa.list_(pa.float32()), "knowledge.preferred_score (None: D "
           "prefers the object's own area)"),
        _f("tricl_node", pa.list_(pa.list_(pa.float32())), "knowledge.node_features: projected "
           "w_i"),
        _f("tricl_area", pa.list_(pa.list_(pa.float32())), "knowledge.area_features: the "
           "object's area's projected d_j"),
    ]
)

PREDICTIONS = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("plan", _plan, "predicted plan, one step per element (empty when the output was "
           "empty; unparsable text is kept as steps so that it is scored, never dropped)"),
        _f("planner", pa.string(), "who planned: tiny | internvl | retrieval"),
        _f("decoding", pa.string(), "greedy | verified (best of greedy + num_candidates samples "
           "by simulated Exec on the perceived scene) | nearest_task (retrieval)"),
        _f("problem", pa.string(), "'empty output' | 'unparsable: ...' | 'truncated at "
           "max_new_tokens'; null when fine", True),
        _f("raw_output", pa.string(), "the generated text before parsing", True),
        _f("mean_logprob", pa.float64(), "mean token log-probability of the kept plan", True),
        _f("perceived_exec", pa.float64(), "Exec of the kept plan on the perceived scene "
           "(objects.parquet; never the BDDL goal); null when not simulated", True),
        _f("n_candidates", pa.int32(), "plans the choice was made among (1 for greedy)"),
        _f("source_id", pa.string(), "retrieval: the training sample whose plan was copied", True),
    ]
)

EVAL_SAMPLES = pa.schema(
    [
        _f("sample_id", pa.string(), "samples.sample_id"),
        _f("split", pa.string(), "samples.split"),
        _f("scene", pa.string(), "samples.scene"),
        _f("activity", pa.string(), "samples.activity"),
        _f("variant", pa.string(), "normal | counterfactual"),
        _f("n_steps", pa.int32(), "steps in the scored plan"),
        _f("exec", pa.float64(), "executable steps / steps (0 for an empty plan)", True),
        _f("lcs", pa.float64(), "ActPlan-1K LCS against the reference gold plan (also for "
           "instances with malformed BDDL; null without a plan or a reference)", True),
        _f("goal", pa.float64(), "strict check: 1 when the BDDL goal holds in the simulator's "
           "final state, else 0", True),
        _f("corr", pa.float64(), "the judge's verdict (evaluate.judge; default: the fitted "
           "learned judge): 1 = judged a correct plan", True),
        _f("judge_score", pa.float64(), "the learned judge's probability that the plan is "
           "correct (null for rule judges)", True),
        _f("first_failure_step", pa.int32(), "0-based index of the first step that failed", True),
        _f("first_failure_reason", pa.string(), "why that step failed", True),
        _f("unknown_verbs", _str_list, "verbs the verb table does not know"),
        _f("unsatisfied", _str_list, "top-level goal conjuncts false in the final state"),
        _f("goal_progress", pa.float64(), "graded goal satisfaction in [0, 1] (1 = Goal)", True),
        _f("judge_features", pa.string(), "JSON object: the judge's input features "
           "(gala_core.evaluation.judge.ALL_FEATURES)", True),
        _f("trace", pa.string(), "per-step JSON trace: step, verb, grounding, ok, reason"),
        _f("excluded", pa.string(), "why the sample was not simulated (malformed BDDL: LCS "
           "only; no plan: nothing)", True),
    ]
)

ARTIFACTS: dict[str, pa.Schema] = {
    "samples": SAMPLES,
    "objects": OBJECTS,
    "detect_report": DETECT_REPORT,
    "hyperedges": HYPEREDGES,
    "incidence": INCIDENCE,
    "areas": AREAS,
    "attribute_scores": ATTRIBUTE_SCORES,
    "knowledge": KNOWLEDGE,
    "node_embeddings": NODE_EMBEDDINGS,
    "hyperedge_embeddings": HYPEREDGE_EMBEDDINGS,
    "membership": MEMBERSHIP,
    "sft_records": SFT_RECORDS,
    "predictions": PREDICTIONS,
    "eval_samples": EVAL_SAMPLES,
}


def describe(schema: pa.Schema) -> str:
    """Human-readable column list with docs, for ``gala inspect`` and the README."""
    lines = []
    for field in schema:
        doc = (field.metadata or {}).get(b"doc", b"").decode()
        null = "" if not field.nullable else ", nullable"
        lines.append(f"  {field.name}: {field.type}{null} - {doc}")
    return "\n".join(lines)
