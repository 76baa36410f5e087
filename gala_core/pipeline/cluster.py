"""Stage cluster: objects.parquet -> hyperedges.parquet + incidence.parquet."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tqdm import tqdm

from gala_core.config import params_from, require, section
from gala_core.data import schema
from gala_core.data.io import read_table, write_json, write_table
from gala_core.pipeline.common import summary


def cluster(params: dict[str, Any], objects_path: str | Path, hyperedges_out: str | Path,
            incidence_out: str | Path, summary_out: str | Path | None = None,
            progress: bool = True) -> dict:
    from gala_core.scene.hypergraph import ClusterParams, build_hyperedges

    cfg = section(params, "cluster")
    # eps is the benchmark's own: its positions' unit (layout units, or metres on ALFRED)
    eps = require(section(params, "dataset"), "cluster_eps", float, "benchmarks.<name>")
    cp = params_from(ClusterParams, {**cfg, "eps": eps}, "cluster")
    objects = read_table(objects_path, schema.OBJECTS).to_pylist()
    by_sample: dict[str, list[dict]] = {}
    for obj in objects:
        by_sample.setdefault(obj["sample_id"], []).append(obj)
    edges, incidence = [], []
    for sid in tqdm(sorted(by_sample), desc="cluster", unit="sample", disable=not progress):
        e, inc = build_hyperedges(sid, by_sample[sid], cp)
        edges.extend(e)
        incidence.extend(inc)
    write_table(edges, hyperedges_out, schema.HYPEREDGES)
    write_table(incidence, incidence_out, schema.INCIDENCE)
    n_samples = max(1, len(by_sample))
    stats = {
        "samples": len(by_sample),
        "hyperedges": len(edges),
        "noise_singletons": sum(1 for e in edges if e["is_noise"]),
        "mean_hyperedges_per_sample": round(len(edges) / n_samples, 4),
        "mean_hyperedge_size": round(sum(e["size"] for e in edges) / max(1, len(edges)), 4),
    }
    if summary_out:
        write_json(stats, summary_out)
    summary("cluster", f"{stats['hyperedges']} hyperedges over {stats['samples']} samples "
                        f"(mean {stats['mean_hyperedges_per_sample']} per sample, mean size "
                        f"{stats['mean_hyperedge_size']}, {stats['noise_singletons']} noise "
                        f"singletons; eps={cp.eps}, min_samples={cp.min_samples}, "
                        f"noise={cp.noise})")
    return stats
