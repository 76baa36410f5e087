"""SFT records for Step 3: prompt = task description + frames + G_k as XML, target = the plan.

One record per instance. The human turn carries one ``<image>`` placeholder per frame (InternVL's
chat format; a record without frames is a valid text-only sample), the task text and, unless
``sft.knowledge: none``, the hypergraph knowledge G_k as XML: ``hypergraph`` = Step 1's labelled
hypergraph (``knowledge.hypergraph_xml``, the paper's "w/o Tri-view" row), ``refined`` = the
TriCL-refined G_k (``knowledge.knowledge_xml``, the full model). The gpt turn is the gold plan,
one ``action(object)`` step per line, optionally after a short hypergraph chain of thought
(``sft.cot``) that names the areas holding the objects the plan acts on.

A record longer than ``sft.max_context_tokens`` is truncated, knowledge first (trailing objects of
the XML are dropped whole, so the XML stays well formed), then the task text; every truncation is
counted in the stage summary and flagged in the record (``truncated``), never silent.

The XML is read leniently (:func:`parse_knowledge`): areas (``<area label=...>``) hold objects
(``<object id=... label=...>``) whose ``<attribute counterfactual="true|false">`` children are
their states and relations. Unknown tags are ignored, so a richer serializer still parses.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from gala_core.data.plans import parse_step

KNOWLEDGE_CHOICES = ("none", "hypergraph", "refined")
KNOWLEDGE_COLUMN = {"hypergraph": "hypergraph_xml", "refined": "knowledge_xml"}
IMAGE_TOKEN = "<image>"

_AREA_TAGS = {"area", "hyperedge", "region", "zone", "group"}
_OBJECT_TAGS = {"object", "obj", "node", "item", "entity"}
_ATTR_TAGS = {"attribute", "attr", "state", "relation", "property"}
_TRUE = {"true", "1", "yes", "y"}
# Approximate token count when no tokenizer is configured: word pieces and punctuation, which
# over-counts BPE tokens of XML slightly (measured ratio is reported by the stage summary).
_TOKEN_RE = re.compile(r"\w+|[^\w\s]")


@dataclass
class KnowledgeObject:
    """One object of G_k: its id, label, area and attributes (with counterfactual flags)."""

    object_id: str
    label: str
    area: str = ""
    attributes: list[str] = field(default_factory=list)
    counterfactual: list[bool] = field(default_factory=list)


def parse_knowledge(xml_text: str) -> tuple[list[KnowledgeObject], str | None]:
    """Objects of a G_k XML string, and a problem string when it cannot be read."""
    if not xml_text or not xml_text.strip():
        return [], None
    try:
        root = ET.fromstring(xml_text)
    except ET.ParseError as exc:
        return [], f"knowledge XML unparsable ({exc})"
    objects: list[KnowledgeObject] = []

    def walk(node: ET.Element, area: str) -> None:
        tag = node.tag.lower()
        if tag in _AREA_TAGS:
            area = node.get("label") or node.get("name") or node.get("area") or area
        if tag in _OBJECT_TAGS:
            oid = node.get("id") or node.get("object_id") or node.get("name") or ""
            label = node.get("label") or node.get("category") or node.get("name") or oid
            obj = KnowledgeObject(oid, label, area)
            for child in node.iter():
                if child is node or child.tag.lower() not in _ATTR_TAGS:
                    continue
                text = (child.text or child.get("name") or child.get("value") or "").strip()
                if text:
                    obj.attributes.append(" ".join(text.split()))
                    flag = (child.get("counterfactual") or child.get("cf") or "").lower()
                    obj.counterfactual.append(flag in _TRUE)
            objects.append(obj)
            return
        for child in node:
            walk(child, area)

    walk(root, "")
    return objects, None


def count_tokens(text: str, tokenizer=None) -> int:
    if tokenizer is not None:
        return len(tokenizer(text, add_special_tokens=False)["input_ids"])
    return len(_TOKEN_RE.findall(text))


def truncate_xml(xml_text: str, budget: int, tokenizer=None) -> str:
    """Drop trailing objects (then empty areas) until the XML fits ``budget`` tokens."""
    if count_tokens(xml_text, tokenizer) <= budget:
        return xml_text
    try:
        root = ET.fromstring(xml_text)
    except ET.ParseError:
        return ""
    parents = [(p, c) for p in root.iter() for c in list(p) if c.tag.lower() in _OBJECT_TAGS]
    while parents:
        parent, child = parents.pop()
        parent.remove(child)
        text = ET.tostring(root, encoding="unicode")
        if count_tokens(text, tokenizer) <= budget:
            return text
    return "" if count_tokens(ET.tostring(root, encoding="unicode"), tokenizer) > budget \
        else ET.tostring(root, encoding="unicode")


def format_target(plan: list[str], cot: bool, cot_template: str,
                  knowledge: list[KnowledgeObject]) -> str:
    """The gpt turn: the plan one step per line, after the optional hypergraph CoT line."""
    steps = [" ".join(s.split()) for s in plan if s.strip()]
    text = "\n".join(steps)
    if cot and knowledge:
        words = {w for s in steps for a in parse_step(s).args for w in re.split(r"[_\s]+", a)}
        areas: list[str] = []
        for obj in knowledge:
            if obj.area and obj.area not in areas and set(obj.label.split()) & words:
                areas.append(obj.area)
        if areas:
            text = cot_template.format(areas=", ".join(areas)).rstrip("\n") + "\n" + text
    return text


def build_prompt(template: str, task: str, n_frames: int, knowledge_xml: str) -> str:
    images = "".join(f"{IMAGE_TOKEN}\n" for _ in range(n_frames))
    return template.format(images=images, task=task.strip(), knowledge=knowledge_xml).strip()


def tricl_features(objects: list[dict], knowledge_row: dict | None) -> dict:
    """What TriCL learned of each perceived object, aligned with ``objects`` (None for an object
    TriCL has no node of, e.g. an ALFRED fixture): its membership confidence D, the score of the
    area D prefers (None: its own), its projected w_i and its area's projected d_j. Empty lists
    without a TriCL G_k row (``sft.knowledge`` none or hypergraph)."""
    if knowledge_row is None:
        return {"tricl_membership": [], "tricl_preferred": [], "tricl_node": [],
                "tricl_area": []}
    at = {oid: k for k, oid in enumerate(knowledge_row["object_ids"] or [])}
    ks = [at.get(o["object_id"]) for o in objects]

    def column(name: str) -> list:
        values = knowledge_row[name] or []
        return [values[k] if k is not None and k < len(values) else None for k in ks]

    return {"tricl_membership": column("membership"), "tricl_preferred": column("preferred_score"),
            "tricl_node": column("node_features"), "tricl_area": column("area_features")}


def build_record(sample: dict, objects: list[dict], knowledge_xml: str, cfg: dict,
                 tokenizer=None, knowledge_row: dict | None = None) -> dict:
    """One SFT row (schema SFT_RECORDS) for a sample, its perceived objects and its G_k XML;
    ``knowledge_row`` (knowledge.parquet, ``sft.knowledge: refined``) adds TriCL's per-object
    outputs."""
    problems: list[str] = []
    knowledge_objects, problem = parse_knowledge(knowledge_xml)
    if problem:
        problems.append(problem)
        knowledge_xml = ""
    template = cfg["prompt_template"] if cfg["knowledge"] != "none" else cfg["prompt_template_none"]
    plan = list(sample[cfg["target"]] or [])
    target = format_target(plan, cfg["cot"], cfg["cot_template"], knowledge_objects)
    if not plan:
        problems.append(f"no gold plan ({cfg['target']})")
    frames = list(sample["frames"] or [])
    budget = int(cfg["max_context_tokens"])
    task = sample["task"] or ""
    prompt = build_prompt(template, task, len(frames), knowledge_xml)
    # image placeholders expand to many visual tokens in the model; count them as configured
    image_cost = int(cfg["image_tokens"]) * len(frames)
    n_tokens = count_tokens(prompt, tokenizer) + count_tokens(target, tokenizer) + image_cost
    truncated = False
    if n_tokens > budget:
        truncated = True
        fixed = count_tokens(build_prompt(template, task, len(frames), ""), tokenizer) \
            + count_tokens(target, tokenizer) + image_cost
        knowledge_xml = truncate_xml(knowledge_xml, max(0, budget - fixed), tokenizer)
        prompt = build_prompt(template, task, len(frames), knowledge_xml)
        n_tokens = count_tokens(prompt, tokenizer) + count_tokens(target, tokenizer) + image_cost
        if n_tokens > budget:  # the task text itself is too long: keep its head
            words = task.split()
            keep = max(0, len(words) - (n_tokens - budget))
            task = " ".join(words[:keep])
            prompt = build_prompt(template, task, len(frames), knowledge_xml)
            n_tokens = count_tokens(prompt, tokenizer) + count_tokens(target, tokenizer) \
                + image_cost
        problems.append(f"over sft.max_context_tokens={budget}: truncated to {n_tokens} tokens")
    return {
        "sample_id": sample["sample_id"],
        "split": sample["split"],
        "variant": sample["variant"],
        "activity": sample["activity"],
        "task": task,
        "frames": frames,
        "knowledge": cfg["knowledge"],
        "knowledge_xml": knowledge_xml,
        "object_ids": [o["object_id"] for o in objects],
        "object_labels": [o["label"] for o in objects],
        "prompt": prompt,
        "target": target,
        "target_plan": plan,
        "n_tokens": n_tokens,
        "truncated": truncated,
        "problems": problems,
        **tricl_features(objects, knowledge_row),
    }


def internvl_chat_line(record: dict, image_root: str) -> dict:
    """One line of InternVL's chat JSONL: id, image list, conversations human/gpt."""
    line: dict = {"id": record["sample_id"]}
    if record["frames"]:
        line["image"] = list(record["frames"])
    line["conversations"] = [{"from": "human", "value": record["prompt"]},
                             {"from": "gpt", "value": record["target"]}]
    return line


def plan_from_text(text: str) -> list[str]:
    """Steps of a generated gpt turn: drops the CoT line(s) that are no ``verb(args)`` call."""
    from gala_core.data.plans import split_steps

    steps = split_steps(text or "")
    return [s for s in steps if parse_step(s).verb]
