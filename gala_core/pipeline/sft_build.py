"""Stage sft-build: samples + perceived objects + G_k -> data/sft/{split}.parquet + InternVL chat files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json, write_table, write_text
from gala_core.errors import ConfigError, GalaError
from gala_core.pipeline.common import summary


def _tokenizer(path: str | None):
    if not path:
        return None
    if not Path(path).is_dir():
        raise GalaError("sft.tokenizer: folder not found; set it to a local tokenizer folder "
                        "(e.g. the InternVL3 model folder) or null for the word-piece estimate",
                        path=path)
    from transformers import AutoTokenizer

    return AutoTokenizer.from_pretrained(path, local_files_only=True, trust_remote_code=False)


def _gk_token_cost(by_split: dict[str, list[dict]], row_by: dict[str, dict],
                  tokenizer) -> dict | None:
    """What G_k costs the prompt, in tokens per record: its XML as written, and the part that
    TriCL's memberships add (``d`` / ``prefers``, against Step 1's XML of the same areas)."""
    from gala_core.planning.records import count_tokens

    records = [r for rows in by_split.values() for r in rows]
    if not records:
        return None
    written = [count_tokens(r["knowledge_xml"], tokenizer) for r in records]
    out = {"per_record_mean": round(float(np.mean(written)), 1),
           "per_record_max": int(max(written))}
    if row_by:
        from gala_core.tricl.knowledge import strip_memberships

        plain = [count_tokens(strip_memberships(r["knowledge_xml"]), tokenizer) for r in records]
        out["memberships_mean"] = round(float(np.mean(written) - np.mean(plain)), 1)
    return out


def sft_build(params: dict[str, Any], samples_path: str | Path, objects_path: str | Path,
              knowledge_path: str | Path, out_dir: str | Path, progress: bool = True) -> dict:
    cfg = dict(section(params, "sft"))
    knowledge = _check_config(cfg)
    tokenizer = _tokenizer(cfg.get("tokenizer"))
    dataset_root = require(section(params, "dataset"), "root", str, "dataset")

    samples = read_table(samples_path, schema.SAMPLES).to_pylist()
    objects_by: dict[str, list[dict]] = {}
    for obj in read_table(objects_path, schema.OBJECTS).to_pylist():
        objects_by.setdefault(obj["sample_id"], []).append(obj)
    xml_by, row_by = _knowledge(knowledge, knowledge_path)
    by_split, missing_knowledge = _build_records(samples, objects_by, xml_by, row_by, knowledge,
                                                 cfg, tokenizer, progress)

    out_dir = Path(out_dir)
    stats: dict[str, Any] = {"knowledge": knowledge,
                             "splits": _write_splits(by_split, out_dir, dataset_root)}
    stats["gk_tokens"] = _gk_token_cost(by_split, row_by, tokenizer)
    truncated = sum(v["truncated"] for v in stats["splits"].values())
    stats["truncated"] = truncated
    stats["missing_knowledge"] = missing_knowledge
    parts = ", ".join(f"{k} {v['records']}" for k, v in stats["splits"].items())
    cost = stats["gk_tokens"]
    gk_note = (f"G_k {cost['per_record_mean']} tokens per record"
               + (f" ({cost['memberships_mean']} of them TriCL's memberships)"
                  if "memberships_mean" in cost else "") + "; ") if cost else ""
    summary("sft-build", f"{sum(len(v) for v in by_split.values())} records ({parts}); "
                         f"knowledge={knowledge}; {truncated} truncated to sft.max_context_tokens="
                         f"{cfg['max_context_tokens']}; {missing_knowledge} without a G_k row; "
                         f"{gk_note}InternVL chat files in {out_dir / 'internvl'}")
    return stats


def _check_config(cfg: dict[str, Any]) -> str:
    """Check the sft section (knowledge, target, prompt templates, max_context_tokens);
    return ``sft.knowledge``."""
    from gala_core.planning.records import KNOWLEDGE_CHOICES

    knowledge = require(cfg, "knowledge", str, "sft")
    if knowledge not in KNOWLEDGE_CHOICES:
        raise ConfigError(f"sft.knowledge must be one of {', '.join(KNOWLEDGE_CHOICES)}, got "
                          f"{knowledge!r}", path="params.yaml")
    if require(cfg, "target", str, "sft") not in ("gold_1", "gold_2"):
        raise ConfigError(f"sft.target must be gold_1 or gold_2, got {cfg['target']!r}",
                          path="params.yaml")
    for key in ("prompt_template", "prompt_template_none"):
        template = require(cfg, key, str, "sft")
        for field in ("{images}", "{task}") + (("{knowledge}",) if key == "prompt_template"
                                              else ()):
            if field not in template:
                raise ConfigError(f"sft.{key} must contain {field}", path="params.yaml")
    require(cfg, "max_context_tokens", int, "sft")
    return knowledge


def _knowledge(knowledge: str, knowledge_path: str | Path
               ) -> tuple[dict[str, str], dict[str, dict]]:
    """(sample_id -> its G_k XML of the chosen knowledge column, empty for ``none``; sample_id
    -> its knowledge.parquet row, whose TriCL outputs the records carry: ``refined`` only)."""
    from gala_core.planning.records import KNOWLEDGE_COLUMN

    xml_by: dict[str, str] = {}
    row_by: dict[str, dict] = {}
    if knowledge != "none":
        if not Path(knowledge_path).exists():
            raise GalaError("G_k not found; run `dvc repro tricl-encode`, or set sft.knowledge="
                            "none", path=knowledge_path)
        column = KNOWLEDGE_COLUMN[knowledge]
        for row in read_table(knowledge_path, schema.KNOWLEDGE).to_pylist():
            xml_by[row["sample_id"]] = row[column] or ""
            if knowledge == "refined":
                row_by[row["sample_id"]] = row
    return xml_by, row_by


def _build_records(samples: list[dict], objects_by: dict[str, list[dict]],
                   xml_by: dict[str, str], row_by: dict[str, dict], knowledge: str,
                   cfg: dict[str, Any], tokenizer, progress: bool
                   ) -> tuple[dict[str, list[dict]], int]:
    """(split -> SFT records in sample_id order, samples without a G_k row)."""
    from gala_core.benchmarks import registry
    from gala_core.planning.records import build_record

    by_split: dict[str, list[dict]] = {}
    missing_knowledge = 0
    for s in tqdm(sorted(samples, key=lambda r: r["sample_id"]), desc="sft-build",
                  unit="sample", disable=not progress):
        xml = xml_by.get(s["sample_id"], "")
        if knowledge != "none" and s["sample_id"] not in xml_by:
            missing_knowledge += 1
        objects = objects_by.get(s["sample_id"], [])
        hooks = registry.of_sample(s).planner
        if hooks is not None:  # the benchmark's own action language, as the planner reads it
            s, objects = hooks.inputs(s, objects, cfg["target"])
        record = build_record(s, objects, xml, cfg, tokenizer, row_by.get(s["sample_id"]))
        if knowledge != "none" and s["sample_id"] not in xml_by:
            record["problems"].append("no G_k row for this sample in knowledge.parquet")
        by_split.setdefault(s["split"], []).append(record)
    return by_split, missing_knowledge


def _write_splits(by_split: dict[str, list[dict]], out_dir: Path,
                  dataset_root: str) -> dict[str, dict]:
    """Write each split's parquet and InternVL chat file, and ``internvl/meta.json``; return
    split -> its record counts."""
    from gala_core.planning.records import internvl_chat_line

    meta: dict[str, dict] = {}
    splits: dict[str, dict] = {}
    for split, records in sorted(by_split.items()):
        write_table(records, out_dir / f"{split}.parquet", schema.SFT_RECORDS)
        lines = [json.dumps(internvl_chat_line(r, dataset_root), ensure_ascii=False)
                 for r in records]
        write_text("\n".join(lines) + "\n", out_dir / "internvl" / f"{split}.jsonl")
        meta[f"actplan1k_{split}"] = {"root": dataset_root,
                                      "annotation": f"{out_dir.as_posix()}/internvl/{split}.jsonl",
                                      "data_augment": False, "repeat_time": 1,
                                      "length": len(records)}
        splits[split] = {
            "records": len(records),
            "truncated": sum(r["truncated"] for r in records),
            "with_frames": sum(1 for r in records if r["frames"]),
            "without_plan": sum(1 for r in records if not r["target_plan"]),
            "max_tokens": max((r["n_tokens"] for r in records), default=0),
        }
    write_json(meta, out_dir / "internvl" / "meta.json")
    return splits
