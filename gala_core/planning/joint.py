"""Joint training of the tiny planner and TriCL (``finetune.joint``): L = L_plan + λ L_TriCL.

Off (the default), the planner reads TriCL's outputs as tricl-encode wrote them: per mention
the PCA of w_i and of its area's d_j, D's confidence in its own area and whether D prefers
another (``tiny._tricl_features``), fixed numbers. On, those columns are computed in the
planner's forward pass by a live TriCL encoder, so the plan loss's gradient reaches it:

- the encoder, projection heads and D start from tricl-encode's ``encoder.pt`` (read with
  ``torch.load(weights_only=True)``), with the TriCL params it was trained with (its views,
  temperatures and loss terms: the checkpoint records them);
- two learned ``Linear(width -> tricl.planner_dim)`` replace the PCAs, initialised to the PCA of
  the training instances' w_i and d_j under the initial encoder, so training starts from the
  features the planner would otherwise read;
- D's own-area score is the best D(z_i, y_j) over the node's Step 1 hyperedges, ``prefers``
  (another hyperedge of the scene scoring higher) stays a detached 0/1, as G_k's argmax;
- each step adds λ (``finetune.joint.tricl_weight``; the paper's 0.5) times TriCL's own loss
  (:func:`gala_core.tricl.train.loss_terms`, two fresh views from a seeded generator) on the
  mini-batch's scene graphs.

The areas are Step 1's hyperedges, not G_k's refined areas (the refinement is a discrete rule
applied after encoding; on the benchmarks so far train chose no refinement). The finetune stage
saves the encoder beside the planner (``model/joint.safetensors`` and ``joint.json``) and predict
encodes every scene with it (:func:`refeaturise`). A resumed joint run restores the weights and
the optimiser, not the view generator's position, so it draws other views than an
uninterrupted run would.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from gala_core.errors import ConfigError, GalaError

JOINT_WEIGHTS = "joint.safetensors"
JOINT_META = "joint.json"
FORMAT = 1
# the text model tricl-encode names in its checkpoint when tricl.text_model is null
DEFAULT_TEXT_MODEL = "all-MiniLM-L6-v2"


@dataclass(frozen=True, kw_only=True)
class JointParams:
    """``finetune.joint``."""

    enabled: bool
    tricl_weight: float  # λ in L = L_plan + λ L_TriCL

    @classmethod
    def from_params(cls, cfg: dict | None) -> JointParams:
        from gala_core.config import params_from

        p = params_from(cls, cfg, "finetune.joint")
        if p.tricl_weight < 0:
            raise ConfigError(f"finetune.joint.tricl_weight must be >= 0, got {p.tricl_weight}",
                              path="params.yaml")
        return p


@dataclass
class EncoderSpec:
    """What a TriCL encoder was trained with, as its checkpoint records it."""

    tricl: dict  # the tricl params that shaped training (gala_core.tricl.train.trained_params)
    text_model: str
    in_dim: int

    @property
    def text(self):
        from gala_core.tricl.texts import TextParams

        return TextParams.from_dict(self.tricl.get("texts") or {})

    @property
    def train(self):
        from gala_core.tricl.train import TrainParams

        return TrainParams.from_dict(self.tricl)

    def width(self) -> int:
        """w_i's and d_j's width downstream (``tricl.text_residual`` adds the text input)."""
        return self.train.hidden_dim + (self.in_dim if self.train.text_residual else 0)

    def as_dict(self) -> dict:
        return {"tricl": self.tricl, "text_model": self.text_model, "in_dim": self.in_dim}


def read_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], EncoderSpec]:
    """(state dict, spec) of tricl-encode's ``encoder.pt``."""
    from gala_core.tricl.train import read_checkpoint_file

    blob = read_checkpoint_file(path, missing="TriCL checkpoint not found: joint training "
                                "starts from tricl-encode's encoder (run `dvc repro tricl-encode`)")
    p = blob["params"]
    return blob["state_dict"], EncoderSpec(p["tricl"], p["text_model"], int(p["in_dim"]))


def text_embed(spec: EncoderSpec) -> Callable[[list[str]], np.ndarray]:
    """E_θ as tricl-encode used it (the process-wide MiniLM for the default model)."""
    from gala_core.embeddings import shared_embedder

    name = None if spec.text_model == DEFAULT_TEXT_MODEL else spec.text_model
    return shared_embedder(name).encode


# ----------------------------------------------------------------------------- scene graphs


@dataclass
class SceneGraphs:
    """The TriCL graph of every sample with objects, by sample id, and each graph's node row of
    every object id."""

    graphs: Any  # gala_core.tricl.train.IndexedGraphs
    index: dict[str, int]
    node_of: list[dict[str, int]]


def load_scene_graphs(spec: EncoderSpec, paths: dict[str, str | Path],
                      embed: Callable[[list[str]], np.ndarray]) -> SceneGraphs:
    """Step 1's artifacts (``paths``: objects, hyperedges, incidence, areas, scores, samples)
    as tricl-encode reads them, with the encoder's node and hyperedge texts."""
    from gala_core.tricl.instances import load_instances

    missing = sorted({"objects", "hyperedges", "incidence", "areas", "scores", "samples"}
                     - set(paths))
    if missing:
        raise ConfigError(f"finetune.joint needs Step 1's artifacts; missing paths {missing}")
    inst = load_instances(spec.text, paths["objects"], paths["hyperedges"], paths["incidence"],
                          paths["areas"], paths["scores"], paths["samples"], embed)
    if inst.in_dim != spec.in_dim:
        raise GalaError(f"the text encoder gives {inst.in_dim}-wide features, the TriCL "
                        f"checkpoint was trained on {spec.in_dim}", path=paths["objects"])
    objects = inst.inputs.objects
    ids = objects.table.column("object_id").to_pylist()
    node_of = []
    for pos in inst.positions:
        lo, hi = int(objects.offsets[pos]), int(objects.offsets[pos + 1])
        node_of.append({oid: k for k, oid in enumerate(ids[lo:hi])})
    return SceneGraphs(inst.graphs, {sid: k for k, sid in enumerate(inst.sample_ids)}, node_of)


@dataclass
class JointItem:
    """A planner example with its scene graph and, per mention, the node rows it averages."""

    example: Any  # tiny.Example
    graph: int | None  # index into SceneGraphs.graphs (None: the sample has no objects)
    mention_nodes: list[list[int]]


def joint_items(examples: Sequence, records: Sequence[dict], scenes: SceneGraphs
                ) -> list[JointItem]:
    """Each example's :class:`JointItem`: a mention averages the nodes of its objects, as
    ``tiny._tricl_features`` averages their rows of the records."""
    items = []
    for e, r in zip(examples, records):
        k = scenes.index.get(r["sample_id"])
        node_of = scenes.node_of[k] if k is not None else {}
        nodes = [[node_of[o] for o in m.object_ids if o in node_of] for m in e.mentions]
        items.append(JointItem(e, k, nodes))
    return items


def collate_items(items: Sequence[JointItem], scenes: SceneGraphs) -> dict:
    """The planner's batch (``tiny.collate``) plus the scenes' PyG batch (``graph``) and
    ``node_pool`` (B, M, N): each mention's mean over its nodes in that batch."""
    from gala_core.planning import tiny
    from gala_core.tricl.train import collate

    batch = tiny.collate([it.example for it in items])
    # a sample twice in a batch (verified decoding repeats records): one copy of its graph
    ks = list(dict.fromkeys(it.graph for it in items if it.graph is not None))
    graphs = [scenes.graphs[k] for k in ks]
    offsets, total = {}, 0
    for k, g in zip(ks, graphs):
        offsets[k] = total
        total += g.x.size(0)
    pool = torch.zeros(len(items), batch["mention_feats"].shape[1], max(1, total))
    for b, it in enumerate(items):
        if it.graph is None:
            continue
        for row, nodes in enumerate(it.mention_nodes):
            if nodes:
                pool[b, row, [offsets[it.graph] + n for n in nodes]] = 1.0 / len(nodes)
    batch["graph"] = collate(graphs) if graphs else None
    batch["node_pool"] = pool
    return batch


# ---------------------------------------------------------------------------------- modules


class JointTriCL(nn.Module):
    """TriCL's encoder, heads and D with the two projections into the planner's TriCL block."""

    def __init__(self, spec: EncoderSpec, dim: int):
        super().__init__()
        from gala_core.tricl.models import TriCL

        tp = spec.train
        self.spec, self.dim = spec, dim
        self.text_residual = tp.text_residual
        self.tricl = TriCL(spec.in_dim, tp.hidden_dim, tp.proj_dim, tp.layers, tp.node_skip)
        self.node_proj = nn.Linear(spec.width(), dim)
        self.edge_proj = nn.Linear(spec.width(), dim)

    def embed(self, graph) -> tuple[torch.Tensor, ...]:
        """(w, d, z, y) of a PyG batch, unmasked; w, d with their text under text_residual."""
        w, d, z, y = self.tricl(graph.x, graph.e_attr, graph.hyperedge_index)
        if self.text_residual:
            w, d = torch.cat([w, graph.x], dim=1), torch.cat([d, graph.e_attr], dim=1)
        return w, d, z, y

    def node_values(self, graph) -> torch.Tensor:
        """(N, 2 dim + 2) per node: projected w_i, the mean projected d_j of its hyperedges,
        D's best score over them (0 without one) and whether another hyperedge of its scene
        scores higher (detached)."""
        from gala_core.tricl.train import edge_batch

        w, d, z, y = self.embed(graph)
        n, m = w.size(0), d.size(0)
        inc = torch.zeros(n, m, dtype=torch.bool)
        inc[graph.hyperedge_index[0], graph.hyperedge_index[1]] = True
        count = inc.sum(1, keepdim=True)
        area = (inc.float() @ self.edge_proj(d)) / count.clamp(min=1)
        same = graph.batch.unsqueeze(1) == edge_batch(graph).unsqueeze(0)
        scores = self.tricl.membership_scores(z, y)
        own = scores.masked_fill(~inc, -1.0).max(dim=1).values if m else scores.new_zeros(n)
        has = count.squeeze(1) > 0
        own = torch.where(has, own, torch.zeros_like(own))
        other = (scores.masked_fill(~same | inc, -1.0).max(dim=1).values if m
                 else scores.new_full((n,), -1.0))
        prefers = ((other > own) & has).float().detach()
        return torch.cat([self.node_proj(w), area, own.unsqueeze(1), prefers.unsqueeze(1)], 1)

    def block(self, batch: dict) -> torch.Tensor:
        """(B, M, 2 dim + 2): the TriCL block's value columns of every mention."""
        if batch["graph"] is None:
            b, mm, _ = batch["node_pool"].shape
            return batch["node_pool"].new_zeros(b, mm, 2 * self.dim + 2)
        return batch["node_pool"] @ self.node_values(batch["graph"])

    @torch.no_grad()
    def init_projections(self, scenes: SceneGraphs, graph_ids: Sequence[int]) -> None:
        """Set node_proj / edge_proj to the PCA of w_i / d_j over the graphs ``graph_ids``
        under the current encoder (tricl-encode's projection, refitted on these instances)."""
        from gala_core.tricl.features import fit_projection
        from gala_core.tricl.train import collate

        ws, ds = [], []
        for start in range(0, len(graph_ids), 256):
            w, d, _, _ = self.embed(collate([scenes.graphs[k]
                                             for k in graph_ids[start:start + 256]]))
            ws.append(w.double().numpy())
            ds.append(d.double().numpy())
        for proj, rows in ((self.node_proj, ws), (self.edge_proj, ds)):
            rows = np.concatenate(rows) if rows else np.zeros((0, proj.in_features))
            pca = fit_projection(rows, self.dim).pca
            weight = np.zeros((self.dim, proj.in_features))
            bias = np.zeros(self.dim)
            if pca is not None:
                c = pca.components_  # transform(x) = (x - mean) @ c.T
                weight[:len(c)] = c
                bias[:len(c)] = -pca.mean_ @ c.T
            proj.weight.copy_(torch.as_tensor(weight, dtype=torch.float32))
            proj.bias.copy_(torch.as_tensor(bias, dtype=torch.float32))


def splice_block(feats: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Mention features with the TriCL block's value columns replaced by ``values`` (the
    last column, whether a mention has a node, is kept), zero where a mention has none."""
    width = values.shape[-1] + 1
    has = feats[..., -1:]
    return torch.cat([feats[..., :-width], values * has, has], dim=-1)


class JointPlanner(nn.Module):
    """The tiny planner over a live TriCL block; ``forward`` is L_plan + λ L_TriCL."""

    def __init__(self, planner: nn.Module, joint: JointTriCL, tricl_weight: float, seed: int):
        super().__init__()
        self.planner, self.joint, self.tricl_weight = planner, joint, tricl_weight
        self.train_params = joint.spec.train
        self.generator = torch.Generator().manual_seed(seed)  # TriCL's views
        self.last_terms: dict[str, float] = {}

    def forward(self, batch: dict) -> torch.Tensor:
        from gala_core.tricl.losses import tricl_loss
        from gala_core.tricl.train import loss_terms

        feats = splice_block(batch["mention_feats"], self.joint.block(batch))
        loss = self.planner({**batch, "mention_feats": feats})
        self.last_terms = {"plan": float(loss.detach())}
        if self.tricl_weight and batch["graph"] is not None:
            p = self.train_params
            terms = loss_terms(self.joint.tricl, batch["graph"], p, self.generator)
            tricl = tricl_loss(terms, p.losses, p.alpha_g, p.alpha_m)
            self.last_terms["tricl"] = float(tricl.detach())
            loss = loss + self.tricl_weight * tricl
        return loss


def build(planner: nn.Module, examples: Sequence, records: Sequence[dict], checkpoint: str | Path,
          paths: dict[str, str | Path], p: JointParams, seed: int,
          embed: Callable[[list[str]], np.ndarray] | None = None
          ) -> tuple[JointPlanner, list[JointItem], SceneGraphs]:
    """The joint model for training on ``examples`` (of ``records``), initialised from
    ``checkpoint``, with its items and scene graphs."""
    state, spec = read_checkpoint(checkpoint)
    dim = planner.cfg.tricl_dim
    if not dim:
        raise ConfigError("finetune.joint needs TriCL's block in the planner's features "
                          "(sft.knowledge: refined, tricl.planner_dim >= 1)", path="params.yaml")
    scenes = load_scene_graphs(spec, paths, embed or text_embed(spec))
    joint = JointTriCL(spec, dim)
    joint.tricl.load_state_dict(state)
    items = joint_items(examples, records, scenes)
    joint.init_projections(scenes, sorted({it.graph for it in items if it.graph is not None}))
    return JointPlanner(planner, joint, p.tricl_weight, seed), items, scenes


def save_joint(joint: JointTriCL, model_dir: str | Path, p: JointParams) -> None:
    """The jointly trained encoder beside the planner (``joint.safetensors``, ``joint.json``)."""
    from safetensors.torch import save_file

    from gala_core.data.io import atomic_path, write_json

    model_dir = Path(model_dir)
    model_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in joint.state_dict().items()}
    with atomic_path(model_dir / JOINT_WEIGHTS) as tmp:
        save_file(state, str(tmp), metadata={"format": "pt"})
    write_json({"format": FORMAT, "dim": joint.dim, "tricl_weight": p.tricl_weight,
                **joint.spec.as_dict()}, model_dir / JOINT_META)


def load_joint(model_dir: str | Path) -> JointTriCL | None:
    """The jointly trained encoder saved with a planner, or None when it was trained alone."""
    from safetensors.torch import load_file

    model_dir = Path(model_dir)
    meta_path = model_dir / JOINT_META
    if not meta_path.exists():
        return None
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != FORMAT or not (model_dir / JOINT_WEIGHTS).exists():
        raise GalaError("joint.json without its weights, or of another version; rerun "
                        "finetune", path=meta_path)
    joint = JointTriCL(EncoderSpec(meta["tricl"], meta["text_model"], int(meta["in_dim"])),
                       int(meta["dim"]))
    joint.load_state_dict(load_file(str(model_dir / JOINT_WEIGHTS)))
    joint.eval()
    return joint


@torch.no_grad()
def refeaturise(examples: Sequence, records: Sequence[dict], joint: JointTriCL,
                scenes: SceneGraphs, batch_size: int = 64) -> None:
    """Write the jointly trained encoder's TriCL block into each example's mention features
    (what the planner read in training), in place."""
    items = joint_items(examples, records, scenes)
    for start in range(0, len(items), batch_size):
        chunk = items[start:start + batch_size]
        batch = collate_items(chunk, scenes)
        feats = splice_block(batch["mention_feats"], joint.block(batch))
        for b, it in enumerate(chunk):
            n = len(it.example.mentions)
            it.example.mention_feats = feats[b, :n].numpy().astype(np.float32)
