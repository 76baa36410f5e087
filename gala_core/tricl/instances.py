"""TriCL's instances: Step 1's labelled hypergraphs read into one graph per instance.

Shared by the tricl-encode stage and joint training (``finetune.tiny.joint``), so planning
reads the same graphs without importing ``gala_core.pipeline``. The inputs stay columnar (Arrow)
and are read a chunk of samples at a time; an instance keeps only its text ids and incidences
(its features are rows of one table of distinct text embeddings,
:class:`~gala_core.tricl.train.IndexedGraphs`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
from tqdm import tqdm

from gala_core.data import schema
from gala_core.data.io import read_table
from gala_core.errors import GalaError

if TYPE_CHECKING:
    from gala_core.tricl.texts import TextParams

# instances per chunk: the encoder's batch, and what the load and output passes hold at once
CHUNK = 256
#: Step 1's artifacts that :func:`load_instances` reads, in its argument order, by the names
#: ``finetune(graphs=...)`` / ``predict(graphs=...)`` take them, as a benchmark's data folder
#: (``data/<benchmark>/``) holds them
INPUT_FILES = {"objects": "objects.parquet", "hyperedges": "hyperedges.parquet",
               "incidence": "incidence.parquet", "areas": "areas.parquet",
               "scores": "attribute_scores.parquet", "samples": "samples.parquet"}
SAMPLE_COLUMNS = ("sample_id", "split", "activity", "dataset", "bddl_ok", "bddl", "bddl_path",
                  "meta_json")


@dataclass
class Grouped:
    """An input table with its rows grouped by sample, in samples.parquet's order (rows of a
    sample keep their file order): sample position p owns rows ``offsets[p]:offsets[p + 1]``."""

    table: pa.Table
    offsets: np.ndarray

    @classmethod
    def of(cls, table: pa.Table, sample_ids: pa.Array) -> tuple[Grouped, list[str]]:
        """The grouped table and the sample ids of its rows that samples.parquet lacks (those
        rows are left out), sorted."""
        import pyarrow.compute as pc

        codes = pc.index_in(table["sample_id"], value_set=sample_ids).fill_null(-1).to_numpy()
        order = np.argsort(codes, kind="stable")
        unknown = order[codes[order] < 0]
        order = order[codes[order] >= 0]
        offsets = np.searchsorted(codes[order], np.arange(len(sample_ids) + 1))
        missing = sorted(set(table["sample_id"].take(pa.array(unknown)).to_pylist()))
        return cls(table.take(pa.array(order)), offsets), missing

    def rows(self, first: int, last: int) -> list[list[dict]]:
        """The rows of sample positions ``first`` .. ``last - 1``, one list per sample."""
        lo, hi = int(self.offsets[first]), int(self.offsets[last])
        rows = self.table.slice(lo, hi - lo).to_pylist()
        return [rows[self.offsets[p] - lo:self.offsets[p + 1] - lo] for p in range(first, last)]


@dataclass
class Inputs:
    """Step 1's artifacts the output pass reads again, columnar and grouped by sample
    (incidence and scores are read by the load pass only, samples a chunk at a time)."""

    sample_ids: list[str]
    objects: Grouped
    hyperedges: Grouped
    areas: Grouped

    def chunk(self, first: int, last: int) -> dict[str, list[list[dict]]]:
        return {name: getattr(self, name).rows(first, last)
                for name in ("objects", "hyperedges", "areas")}


def input_paths(data: str | Path) -> dict[str, Path]:
    """:data:`INPUT_FILES` in the benchmark data folder ``data``, in load_instances' order."""
    return {name: Path(data) / file for name, file in INPUT_FILES.items()}


def read_inputs(objects_path, hyperedges_path, areas_path, samples_path) -> Inputs:
    ids = read_table(samples_path, schema.SAMPLES, ["sample_id"]).column("sample_id")
    ids = ids.combine_chunks()
    objects, unknown = Grouped.of(read_table(objects_path, schema.OBJECTS, [
        "sample_id", "object_id", "label", "attributes"]), ids)
    if unknown:
        raise GalaError(f"objects of sample {unknown[0]!r} that samples.parquet does not list "
                        "(rerun prepare and detect on the same dataset)", path=objects_path)
    hyperedges = _grouped(hyperedges_path, schema.HYPEREDGES, ["sample_id", "hyperedge_id"], ids)
    areas = _grouped(areas_path, schema.AREAS, ["sample_id", "hyperedge_id", "area_label"], ids)
    return Inputs(ids.to_pylist(), objects, hyperedges, areas)


def _grouped(path, sch: pa.Schema, columns: list[str], ids: pa.Array) -> Grouped:
    return Grouped.of(read_table(path, sch, columns), ids)[0]


def sample_batches(samples_path, batch_rows: int):
    """samples.parquet's :data:`SAMPLE_COLUMNS` as row dicts, ``batch_rows`` rows at a time,
    in file order (the BDDL and ALFRED's metadata are large: never all at once)."""
    import pyarrow.parquet as pq

    missing = [c for c in SAMPLE_COLUMNS if c not in pq.read_schema(samples_path).names]
    if missing:
        raise GalaError(f"artifact lacks columns {missing}; rerun the stage that writes it",
                        path=samples_path)
    rows: list[dict] = []
    for batch in pq.ParquetFile(samples_path).iter_batches(batch_size=batch_rows,
                                                           columns=list(SAMPLE_COLUMNS)):
        rows += batch.to_pylist()  # Parquet may cut batches short: re-cut them exactly
        while len(rows) >= batch_rows:
            yield rows[:batch_rows]
            rows = rows[batch_rows:]
    if rows:
        yield rows


@dataclass
class Instances:
    """Every instance with objects, ready for TriCL, in samples.parquet's order: per instance
    its sample position, id, split and activity, its graph (``graphs``: node and hyperedge text
    ids into ``texts`` / ``table``, incidence pairs) and the counterfactual flag of each of its
    objects' attributes (flattened); per node its reference room (``node_rooms``)."""

    inputs: Inputs
    positions: list[int]
    sample_ids: list[str]
    splits: list[str]
    activities: list[str]
    flags: list[np.ndarray]
    node_rooms: list[str | None]
    texts: list[str]
    graphs: Any  # IndexedGraphs
    in_dim: int
    missing_area: int
    unscored: int

    @property
    def table(self) -> np.ndarray:
        return self.graphs.table

    def node_instance(self) -> np.ndarray:
        """The instance index of every node, in node order."""
        sizes = [len(ids) for ids in self.graphs.node_ids]
        return np.repeat(np.arange(len(sizes)), sizes)

    def node_offsets(self) -> np.ndarray:
        """The first node row of every instance (and the number of nodes, last)."""
        return np.concatenate([[0], np.cumsum([len(ids) for ids in self.graphs.node_ids])])


def _instance(sid: str, objs: list[dict], edges: list[dict], incidence: list[dict],
              areas: list[dict], scores: list[dict], text_p: TextParams, text_id: dict,
              incidence_path) -> dict:
    """One instance's text ids, pairs, flags and counts (texts get ids in ``text_id``)."""
    from gala_core.tricl.texts import hyperedge_text, is_counterfactual, node_text

    row = {o["object_id"]: i for i, o in enumerate(objs)}
    col = {e["hyperedge_id"]: j for j, e in enumerate(edges)}
    pairs = set()
    for inc in incidence:
        if inc["object_id"] not in row or inc["hyperedge_id"] not in col:
            raise GalaError(f"incidence row ({inc['object_id']}, {inc['hyperedge_id']}) of "
                            f"sample {sid!r} names an object or hyperedge that objects / "
                            "hyperedges.parquet lack (rerun cluster)", path=incidence_path)
        if inc["weight"] != 0:
            pairs.add((row[inc["object_id"]], col[inc["hyperedge_id"]]))
    area_of = {a["hyperedge_id"]: a["area_label"] for a in areas}
    labels = [area_of.get(e["hyperedge_id"]) for e in edges]
    score_of: dict[str, dict[str, float | None]] = {}
    for r in scores:
        score_of.setdefault(r["object_id"], {})[r["attribute"]] = r["r"]
    per_object = [score_of.get(o["object_id"], {}) for o in objs]
    texts = [node_text(o["label"], o["attributes"], sc, text_p)
             for o, sc in zip(objs, per_object)]
    texts += [hyperedge_text(lab, text_p) for lab in labels]
    ids = np.array([text_id.setdefault(t, len(text_id)) for t in texts], dtype=np.int64)
    flags = np.array([is_counterfactual(sc.get(a), text_p.counterfactual_threshold)
                      for o, sc in zip(objs, per_object) for a in o["attributes"]], dtype=bool)
    return {"node_ids": ids[:len(objs)], "edge_ids": ids[len(objs):],
            "pairs": np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2), "flags": flags,
            "missing_area": sum(lab is None for lab in labels),
            "unscored": sum(a not in sc for o, sc in zip(objs, per_object)
                            for a in o["attributes"])}


def load_instances(text_p: TextParams, objects_path: str | Path, hyperedges_path: str | Path,
                   incidence_path: str | Path, areas_path: str | Path, scores_path: str | Path,
                   samples_path: str | Path, embed: Callable[[list[str]], np.ndarray],
                   progress: bool = False,
                   rooms: Callable[[dict], tuple[dict[str, str | None], str | None]] | None
                   = None) -> Instances:
    """Read Step 1's hypergraphs with their area labels and scores, build the node texts c_i and
    hyperedge texts z_j (``text_p``: :class:`~gala_core.tricl.texts.TextParams`), encode each
    distinct text once with ``embed`` and index one graph per instance into that table.

    ``rooms(sample)`` gives (instance -> reference room, the room of a one-room scene): the
    room probe's targets, which only a benchmark knows (the stage passes its lookup; None:
    every node's room is None, as joint training needs none)."""
    from gala_core.tricl.train import IndexedGraphs

    inputs = read_inputs(objects_path, hyperedges_path, areas_path, samples_path)
    ids = pa.array(inputs.sample_ids, pa.string())
    extra = {"incidence": _grouped(incidence_path, schema.INCIDENCE,
                                   ["sample_id", "object_id", "hyperedge_id", "weight"], ids),
             "scores": _grouped(scores_path, schema.ATTRIBUTE_SCORES,
                                ["sample_id", "object_id", "attribute", "r"], ids)}
    text_id: dict[str, int] = {}
    parts: dict[str, list] = {k: [] for k in ("positions", "sample_ids", "splits", "activities",
                                              "node_ids", "edge_ids", "pairs", "flags",
                                              "node_rooms")}
    counts = {"missing_area": 0, "unscored": 0}
    n = len(inputs.sample_ids)
    batches = sample_batches(samples_path, CHUNK)
    for first in tqdm(range(0, n, CHUNK), desc="tricl-encode[load]", unit="chunk",
                      disable=not progress):
        last = min(n, first + CHUNK)
        chunk = {**inputs.chunk(first, last),
                 **{name: g.rows(first, last) for name, g in extra.items()}}
        for k, sample in enumerate(next(batches)):
            objs = chunk["objects"][k]
            if not objs:
                continue  # no objects: an empty G_k, no graph
            inst = _instance(sample["sample_id"], objs, *(chunk[name][k] for name in (
                "hyperedges", "incidence", "areas", "scores")), text_p, text_id, incidence_path)
            by_name, scene = rooms(sample) if rooms is not None else ({}, None)
            parts["node_rooms"] += [by_name[o["object_id"]] if o["object_id"] in by_name
                                    else scene for o in objs]
            for key, value in (("positions", first + k), ("sample_ids", sample["sample_id"]),
                               ("splits", sample["split"]), ("activities", sample["activity"])):
                parts[key].append(value)
            for key in ("node_ids", "edge_ids", "pairs", "flags"):
                parts[key].append(inst[key])
            for key in counts:
                counts[key] += inst[key]
    del extra
    pa.default_memory_pool().release_unused()  # Arrow's pool keeps freed pages
    texts, table = _embed_texts(text_id, embed, objects_path)
    remap = np.empty(len(text_id), dtype=np.int64)  # first-seen id -> sorted position
    remap[[text_id[t] for t in texts]] = np.arange(len(texts))
    graphs = IndexedGraphs(table, [remap[i] for i in parts["node_ids"]],
                           [remap[i] for i in parts["edge_ids"]], parts["pairs"])
    return Instances(inputs, parts["positions"], parts["sample_ids"], parts["splits"],
                     parts["activities"], parts["flags"], parts["node_rooms"], texts, graphs,
                     int(table.shape[1]), counts["missing_area"], counts["unscored"])


def _embed_texts(text_id: dict[str, int], embed: Callable[[list[str]], np.ndarray],
                 objects_path) -> tuple[list[str], np.ndarray]:
    """The distinct texts, sorted, and their E_θ rows (float32), ``embed`` called once."""
    from gala_core.tricl.texts import encode_distinct

    texts = sorted(text_id)
    table = encode_distinct(texts, embed) if texts else np.zeros((0, 0), np.float32)
    if table.ndim != 2 or table.shape[0] == 0 or table.shape[1] == 0:
        raise GalaError("no objects to encode (run detect and cluster first)", path=objects_path)
    return texts, np.ascontiguousarray(table)


class Subset:
    """``graphs[k]`` for the indices ``index``, read lazily (a list of graphs would hold every
    training graph's features at once)."""

    def __init__(self, graphs, index: list[int]):
        self.graphs, self.index = graphs, index

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int):
        return self.graphs[self.index[k]]
