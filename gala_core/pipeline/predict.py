"""Stage predict: the finetuned planner (+ retrieval baseline) -> data/predictions/{split}.parquet.

Every split of ``data/sft`` except train gets one file with, per instance: the planner's greedy
plan (``decoding=greedy``), with ``planner.num_candidates`` > 1 the verifier-selected plan
(``decoding=verified``, :mod:`gala_core.planning.decoding`), and the retrieval baseline's copied
plan (``planner=retrieval``; its query is ``benchmarks.<name>.retrieval_query``: the whole task text, or
on ALFRED its goal sentence alone). On ALFRED the planners' canonical steps are written back as
ALFRED's actions and the verifier is ALFRED's executor on the perceived scene
(:mod:`gala_core.benchmarks.alfred.planner`). An empty or unparsable output is kept with its
``problem`` so that evaluate scores it (Exec 0), never dropped.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core.config import require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_table
from gala_core.errors import ConfigError, GalaError
from gala_core.pipeline.common import summary


def _row(sample_id: str, plan: list[str], planner: str, decoding: str, *, problem=None,
         raw=None, logprob=None, perceived=None, n_candidates=1, source_id=None) -> dict:
    return {"sample_id": sample_id, "plan": plan, "planner": planner, "decoding": decoding,
            "problem": problem, "raw_output": raw, "mean_logprob": logprob,
            "perceived_exec": perceived, "n_candidates": n_candidates, "source_id": source_id}


def plan_problem(raw: str | None, plan: list[str], hit_limit: bool) -> str | None:
    """Why an output is not a usable plan: empty, unparsable, or cut at max_new_tokens."""
    from gala_core.data.plans import parse_step

    if raw is not None and not raw.strip():
        return "empty output"
    if not plan:
        return "empty output"
    if not any(parse_step(s).verb for s in plan):
        return "unparsable: no verb(args) step in the output"
    if hit_limit:
        return "truncated at max_new_tokens"
    return None


class TinyRunner:
    """Greedy and sampled plans from the tiny planner, batched."""

    name = "tiny"

    def __init__(self, model_dir: Path, params: dict, graphs: dict | None = None, embed=None):
        from gala_core.planning import joint, tiny

        self.tiny, self.joint_module = tiny, joint
        self.model, self.meta = tiny.load_model(model_dir)
        self._encoder = None  # loaded on a feature-cache miss only
        # a planner trained jointly with TriCL reads its TriCL block from its own encoder
        self.joint = joint.load_joint(model_dir)
        self.scenes = None
        if self.joint is not None:
            if not graphs:
                raise GalaError("this planner was trained jointly with TriCL: predict needs "
                                "Step 1's artifacts (stages/predict.py --hyperedges ...)",
                                path=model_dir)
            self.scenes = joint.load_scene_graphs(self.joint.spec, graphs,
                                                  embed or joint.text_embed(self.joint.spec))

    @property
    def encoder(self):
        if self._encoder is None:
            self._encoder = self.tiny.text_encoder(self.model.cfg.text_encoder)
        return self._encoder

    def featurise_split(self, records: list[dict], parquet: Path) -> list:
        """Every record of the split file ``parquet``, featurised: from the feature cache when
        this file was featurised before with this planner's input settings (a rerun after a
        decoding param edit, a Table 2 cell whose SFT records did not change), which then
        never loads the text model."""
        from gala_core.planning.feature_cache import cached_featurise

        return cached_featurise(parquet, records, self.model.cfg, lambda: self.encoder,
                                with_targets=False)[0]

    def prepare(self, records: list[dict], examples: list | None = None) -> list:
        """The examples of ``records`` (``examples``: already featurised), each with the jointly
        trained encoder's TriCL block where the planner was trained jointly."""
        if examples is None:
            examples = self.tiny.featurise(records, self.model.cfg, self.encoder,
                                           with_targets=False)
        if self.joint is not None:
            self.joint_module.refeaturise(examples, records, self.joint, self.scenes)
        return examples

    def run(self, items: list, max_new_tokens: int, temperature: float = 0.0,
            generator=None, copies: int = 1) -> list[tuple[str, list[str], float, bool]]:
        """Plans of ``items * copies`` (copy-major), the items encoded once."""
        seqs, logps, hit = self.model.generate(self.tiny.collate(items), max_new_tokens,
                                               temperature, generator, copies=copies)
        out = []
        for e, s, lp, h in zip(items * copies, seqs, logps, hit):
            plan = self.tiny.decode_tokens(s, e.mentions)
            out.append(("\n".join(plan), plan, float(lp), bool(h)))
        return out


class InternVLRunner:
    """Greedy and sampled plans from the finetuned InternVL (GPU when there is one).

    Its own batching (``planner.internvl``): the stage hands it ``batch_size`` records at a
    time, and each ``generate`` call holds at most ``max_sequences`` sequences (records x
    candidates are cut into chunks), which bounds the KV cache (conf/planner/default.yaml states
    the memory). Sampling is seeded per chunk from the stage's generator (``planner.seed``).
    """

    name = "internvl"

    def __init__(self, model_dir: Path, params: dict):
        import torch

        from gala_core.planning import internvl as ivl

        self.batch_size, self.max_sequences = internvl_batching(section(params, "planner"))
        self.device = "cuda" if torch.cuda.is_available() else "cpu"
        dtype = torch.bfloat16 if self.device == "cuda" else torch.float32
        model, tokenizer, _ = ivl.load_finetuned(model_dir, dtype)
        opts = ivl.InternVLOptions.from_params(section(params, "finetune").get("internvl") or {})
        self.planner = ivl.InternVLPlanner(model.to(self.device), tokenizer, opts,
                                           image_root=require(section(params, "dataset"), "root", str, "dataset"))

    def prepare(self, records: list[dict]) -> list:
        return records

    def run(self, items: list, max_new_tokens: int, temperature: float = 0.0,
            generator=None, copies: int = 1) -> list[tuple[str, list[str], float | None, bool]]:
        """Plans of ``items * copies`` (copy-major), in chunks of ``max_sequences``."""
        import torch

        from gala_core.data.plans import split_steps
        from gala_core.planning.records import plan_from_text

        items = items * copies
        texts = []
        for i in range(0, len(items), self.max_sequences):
            seed = None
            if temperature > 0:  # one draw per chunk from the stage's seeded generator
                seed = int(torch.randint(0, 2**31 - 1, (1,), generator=generator)) \
                    if generator is not None else 0
            texts += self.planner.generate(items[i:i + self.max_sequences], max_new_tokens,
                                           do_sample=temperature > 0,
                                           temperature=temperature or 1.0, device=self.device,
                                           seed=seed)
        out = []
        for (text,) in texts:
            plan = plan_from_text(text) or split_steps(text)  # unparsable text stays, scored
            n_new = len(self.planner.tokenizer(text, add_special_tokens=False)["input_ids"])
            out.append((text, plan, None, n_new >= max_new_tokens))
        return out


def internvl_batching(pcfg: dict) -> tuple[int, int]:
    """(records per batch, sequences per ``generate`` call) of the internvl backend."""
    cfg = section(pcfg, "internvl")
    batch_size = require(cfg, "batch_size", int, "planner.internvl")
    max_sequences = require(cfg, "max_sequences", int, "planner.internvl")
    if batch_size < 1 or max_sequences < 1:
        raise ConfigError("planner.internvl.batch_size and max_sequences must be >= 1",
                          path="params.yaml")
    return batch_size, max_sequences


def predict(params: dict[str, Any], sft_dir: str | Path, objects_path: str | Path,
            model_dir: str | Path, out_dir: str | Path, progress: bool = True,
            graphs: dict[str, str | Path] | None = None, embed=None) -> dict:
    """Write every non-train split's predictions (module docstring).

    Args:
        graphs (dict, optional): Step 1's artifacts (objects, hyperedges, incidence, areas,
            scores, samples), read only for a tiny planner trained jointly with TriCL
            (``finetune.joint``), whose encoder then encodes every scene.
        embed (callable, optional): replaces E_θ for those scene graphs (tests).
    """
    import torch

    pcfg = section(params, "planner")
    max_new = require(pcfg, "max_new_tokens", int, "planner")
    n_cand = require(pcfg, "num_candidates", int, "planner")
    batch_size = require(pcfg, "batch_size", int, "planner")
    temperature = require(pcfg, "temperature", float, "planner")
    if max_new < 1 or n_cand < 1 or batch_size < 1:
        raise ConfigError("planner.max_new_tokens, num_candidates and batch_size must be >= 1",
                          path="params.yaml")
    backend = require(section(params, "finetune"), "backend", str, "finetune")
    threads = int(section(params, "finetune").get("num_threads") or 0)
    if threads:
        torch.set_num_threads(threads)
    sft_dir, model_dir = Path(sft_dir), Path(model_dir)
    if not model_dir.exists():
        raise GalaError("finetuned model folder not found; run `dvc repro finetune`",
                        path=model_dir)
    runner = (TinyRunner(model_dir, params, graphs, embed) if backend == "tiny"
              else InternVLRunner(model_dir, params))
    batch_size = getattr(runner, "batch_size", batch_size)  # internvl: planner.internvl
    splits = sorted(p.stem for p in sft_dir.glob("*.parquet") if p.stem != "train")
    if not splits:
        raise GalaError("no split besides train to predict for", path=sft_dir)
    train_records = read_table(sft_dir / "train.parquet", schema.SFT_RECORDS).to_pylist()
    objects_by: dict[str, list[dict]] = {}
    for obj in read_table(objects_path, schema.OBJECTS).to_pylist():
        objects_by.setdefault(obj["sample_id"], []).append(obj)
    decoder = _Decoder(params, runner, objects_by, max_new, n_cand, temperature)
    stats: dict[str, Any] = {"backend": backend, "num_candidates": n_cand, "splits": {}}
    for split in splits:
        t0 = time.perf_counter()
        records = read_table(sft_dir / f"{split}.parquet", schema.SFT_RECORDS).to_pylist()
        rows, info = decoder.split(records, split, batch_size, progress,
                                   sft_dir / f"{split}.parquet")
        rows += decoder.retrieval(train_records, records)
        rows.sort(key=lambda r: (r["planner"], r["decoding"], r["sample_id"]))
        write_table(rows, Path(out_dir) / f"{split}.parquet", schema.PREDICTIONS)
        info["seconds"] = round(time.perf_counter() - t0, 1)
        stats["splits"][split] = info
    summary("predict", f"{backend} planner + retrieval baseline; " + _split_texts(stats, n_cand))
    return stats


class _Decoder:
    """Greedy, sampled-and-verified and retrieval plans of a split's records (``planner``
    settings; the benchmark's own output format and verifier when it has them)."""

    def __init__(self, params: dict, runner, objects_by: dict[str, list[dict]], max_new: int,
                 n_cand: int, temperature: float):
        import torch

        from gala_core.benchmarks import registry
        from gala_core.embeddings import shared_embedder
        from gala_core.planning.decoding import sim_config

        self.params, self.runner, self.objects_by = params, runner, objects_by
        self.max_new, self.n_cand, self.temperature = max_new, n_cand, temperature
        self.embedder = shared_embedder()
        self.sim_cfg = sim_config(params)
        dcfg = section(params, "dataset")
        query = require(dcfg, "retrieval_query", str, "dataset")
        if query not in ("task", "goal"):
            raise ConfigError(f"benchmarks.<name>.retrieval_query must be task or goal, got "
                              f"{query!r}", path="params.yaml")
        self.output, self.select, self.query_text = list, None, None
        hooks = registry.get(require(dcfg, "name", str, "dataset")).planner
        if hooks is not None:  # the benchmark's own actions, verified by its own executor
            self.output = hooks.output or list

            def select(rec, cands):
                return hooks.select(rec, objects_by.get(rec["sample_id"], []), cands, params)

            self.select = select
            self.query_text = hooks.goal_sentence if query == "goal" else None
        elif query == "goal":
            raise ConfigError("benchmarks.<name>.retrieval_query: goal needs a benchmark whose "
                              "task text has a separate goal sentence (ALFRED); use task",
                              path="params.yaml")
        self.generator = torch.Generator().manual_seed(require(section(params, "planner"), "seed",
                                                               int, "planner"))

    def split(self, records: list[dict], split: str, batch_size: int, progress: bool,
              parquet: Path | None = None) -> tuple[list[dict], dict]:
        """The planner's rows of one split (every record of the file ``parquet``, in order) and
        its info (problems, perceived Exec)."""
        rows: list[dict] = []
        problems: dict[str, int] = {}
        exec_greedy, exec_kept = [], []
        featurised = (self.runner.featurise_split(records, parquet)
                      if parquet is not None and hasattr(self.runner, "featurise_split")
                      else None)
        for i in tqdm(range(0, len(records), batch_size), desc=f"predict[{split}]",
                      unit="batch", disable=not progress):
            chunk = records[i:i + batch_size]
            items = (self.runner.prepare(chunk) if featurised is None
                     else self.runner.prepare(chunk, featurised[i:i + batch_size]))
            greedy = self.runner.run(items, self.max_new)
            sampled = []
            if self.n_cand > 1:  # B x N sequences; the internvl runner cuts them into chunks
                flat = self.runner.run(items, self.max_new, self.temperature, self.generator,
                                       copies=self.n_cand)
                sampled = [flat[k * len(items):(k + 1) * len(items)]
                           for k in range(self.n_cand)]
            for j, rec in enumerate(chunk):
                rows += self._rows(rec, greedy[j], [s[j] for s in sampled], problems,
                                   exec_greedy, exec_kept)
        info: dict[str, Any] = {"records": len(records), "problems": dict(sorted(problems.items()))}
        if exec_greedy:
            info["perceived_exec_greedy"] = round(sum(exec_greedy) / len(exec_greedy), 4)
            info["perceived_exec_verified"] = round(sum(exec_kept) / len(exec_kept), 4)
        return rows, info

    def _rows(self, rec: dict, greedy: tuple, sampled: list[tuple], problems: dict[str, int],
              exec_greedy: list[float], exec_kept: list[float]) -> list[dict]:
        """The greedy row of one record and, with candidates, its verified row."""
        from gala_core.planning.decoding import perceived_problem, select_candidate

        sid = rec["sample_id"]
        raw, plan, lp, hit = greedy
        plan = self.output(plan)
        problem = plan_problem(raw, plan, hit)
        if problem:
            problems[problem.split(":")[0]] = problems.get(problem.split(":")[0], 0) + 1
        rows = [_row(sid, plan, self.runner.name, "greedy", problem=problem, raw=raw,
                     logprob=lp)]
        if self.n_cand > 1:
            cands = [(c[0], self.output(c[1]), c[2], c[3]) for c in [greedy] + sampled]
            scored = [(c[1], c[2] if c[2] is not None else 0.0) for c in cands]
            if self.select is not None:
                best, scores = self.select(rec, scored)
            else:
                scene = perceived_problem(sid, self.objects_by.get(sid, []))
                best, scores = select_candidate(scored, scene, self.sim_cfg, self.embedder)
            raw_b, plan_b, lp_b, hit_b = cands[best]
            rows[0]["perceived_exec"] = scores[0]
            exec_greedy.append(scores[0])
            exec_kept.append(scores[best])
            rows.append(_row(sid, plan_b, self.runner.name, "verified",
                             problem=plan_problem(raw_b, plan_b, hit_b), raw=raw_b,
                             logprob=lp_b, perceived=scores[best], n_candidates=len(cands)))
        return rows

    def retrieval(self, train_records: list[dict], records: list[dict]) -> list[dict]:
        """The retrieval baseline's rows: the plan of the nearest training task."""
        from gala_core.planning.retrieval import nearest_plans

        return [_row(r["sample_id"], self.output(r["plan"]), "retrieval", "nearest_task",
                     problem=None if r["plan"] else "empty output", source_id=r["source_id"])
                for r in nearest_plans(train_records, records, self.embedder, "target_plan",
                                       self.query_text)]


def _split_texts(stats: dict, n_cand: int) -> str:
    parts = []
    for split, info in stats["splits"].items():
        probs = ", ".join(f"{k} {v}" for k, v in info["problems"].items()) or "none"
        verified = (f", perceived Exec greedy {info['perceived_exec_greedy']:.3f} -> verified "
                    f"{info['perceived_exec_verified']:.3f} (best of {n_cand + 1})"
                    if "perceived_exec_greedy" in info else "")
        parts.append(f"{split}: {info['records']} instances{verified}, greedy problems: {probs},"
                     f" {info['seconds']}s")
    return "; ".join(parts)
