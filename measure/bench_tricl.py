"""Benchmark TriCL training: linear scaling, batching vs a per-graph loop, the real dataset.

1. **Scaling**: one training epoch on G synthetic instance hypergraphs vs 10 G (10x the
   incidences, same sizes per graph as ActPlan-1K's: ~10 objects, ~4 hyperedges); the
   time ratio should stay <= 12x (cost is linear in incidences for a fixed batch size).
2. **Batching**: one epoch on 1,000 small hypergraphs as mini-batches of ``batch_size``
   block-diagonal PyG Batches vs a Python loop that runs forward, backward and an Adam step
   per graph; prints the ratio (target >= 20x).
3. **Dataset**: default training (params.yaml's ``tricl`` section) on every ActPlan-1K
   instance in ``data/`` (train + val: the 321 of the public release, 318 with objects),
   text encoding excluded, timed end to end (target <= 2 min on 2 cores).

    python measure/bench_tricl.py [--threads 1] [--skip-dataset]

Part 3 needs data/{samples,objects,hyperedges,incidence,areas,attribute_scores}.parquet
(``dvc repro`` up to ``counterfactual-score``). Times are wall clock on this machine; only
the ratios transfer to other machines.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def synthetic(count: int, dim: int, seed: int, nodes: tuple[int, int] = (4, 16)):
    import numpy as np
    import torch

    from gala_core.tricl.train import make_graph

    rng = np.random.default_rng(seed)
    graphs = []
    for _ in range(count):
        n = int(rng.integers(*nodes))
        m = max(1, n // 3)
        edge_of = rng.integers(0, m, size=n)
        index = torch.tensor(np.stack([np.arange(n), edge_of]), dtype=torch.long)
        graphs.append(make_graph(torch.tensor(rng.normal(size=(n, dim)), dtype=torch.float32),
                                 torch.tensor(rng.normal(size=(m, dim)), dtype=torch.float32),
                                 index))
    return graphs


def epoch_time(graphs, dim, p, repeats: int = 2) -> float:
    """Best of ``repeats`` one-epoch trainings (each includes model init, as train() does),
    in CPU seconds of this process: on a shared machine wall time measures the neighbours."""
    from dataclasses import replace

    from gala_core.tricl.train import train

    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        train(graphs, dim, replace(p, epochs=1), progress=False)
        best = min(best, time.process_time() - t0)
    return best


def per_graph_loop_time(graphs, dim, p) -> float:
    """One epoch as a Python loop: forward, backward and an Adam step per graph."""
    import torch

    from gala_core.tricl.losses import tricl_loss
    from gala_core.tricl.train import build_model, collate, deterministic, loss_terms

    with deterministic(p.num_threads):
        model = build_model(dim, p)
        optimiser = torch.optim.Adam(model.parameters(), lr=p.lr)
        generator = torch.Generator().manual_seed(p.seed)
        t0 = time.process_time()
        for g in graphs:
            batch = collate([g])
            loss = tricl_loss(loss_terms(model, batch, p, generator), p.losses, p.alpha_g,
                              p.alpha_m)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
        return time.process_time() - t0


def main(argv: list[str] | None = None) -> int:
    from dataclasses import replace

    from gala_core.config import load_params
    from gala_core.tricl.train import TrainParams

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--graphs", type=int, default=300, help="G for the scaling check")
    ap.add_argument("--skip-dataset", action="store_true")
    args = ap.parse_args(argv)
    params = load_params(REPO_ROOT / "params.yaml")
    p = replace(TrainParams.from_dict(params["tricl"]), num_threads=args.threads)
    dim = 384
    print(f"TriCL: layers {p.layers}, hidden {p.hidden_dim}, proj {p.proj_dim}, batch "
          f"{p.batch_size}, losses {list(p.losses)}, threads {p.num_threads}")

    small, large = synthetic(args.graphs, dim, 0), synthetic(10 * args.graphs, dim, 1)
    nnz = [sum(g.hyperedge_index.size(1) for g in gs) for gs in (small, large)]
    t_small, t_large = epoch_time(small, dim, p), epoch_time(large, dim, p)
    print(f"[scaling] {nnz[0]} incidences: {t_small:.2f} CPU s/epoch; {nnz[1]} "
          f"({nnz[1] / nnz[0]:.1f}x): {t_large:.2f} CPU s/epoch -> {t_large / t_small:.1f}x time "
          f"(target <= 12x)")

    tiny = synthetic(1000, dim, 2, nodes=(2, 7))
    t_batched = epoch_time(tiny, dim, p)
    t_loop = per_graph_loop_time(tiny, dim, p)
    print(f"[batching] 1000 small hypergraphs: batched {t_batched:.2f} CPU s/epoch, "
          f"per-graph loop {t_loop:.2f} CPU s/epoch -> {t_loop / t_batched:.1f}x faster batched (target >= 20x)")

    if not args.skip_dataset:
        import torch

        from gala_core.data import schema
        from gala_core.data.io import read_table
        from gala_core.embeddings import shared_embedder
        from gala_core.tricl.texts import TextParams, encode_distinct, hyperedge_text, node_text
        from gala_core.tricl.train import make_graph, train

        data = REPO_ROOT / "data"
        text_p = TextParams.from_dict(params["tricl"].get("texts") or {})
        objects = read_table(data / "objects.parquet", schema.OBJECTS).to_pylist()
        edges = read_table(data / "hyperedges.parquet", schema.HYPEREDGES).to_pylist()
        incidence = read_table(data / "incidence.parquet", schema.INCIDENCE).to_pylist()
        area = {(a["sample_id"], a["hyperedge_id"]): a["area_label"]
                for a in read_table(data / "areas.parquet", schema.AREAS).to_pylist()}
        score: dict = {}
        for r in read_table(data / "attribute_scores.parquet",
                            schema.ATTRIBUTE_SCORES).to_pylist():
            score.setdefault((r["sample_id"], r["object_id"]), {})[r["attribute"]] = r["r"]
        by = {}
        for o in objects:
            by.setdefault(o["sample_id"], {"objects": [], "edges": [], "inc": []})["objects"].append(o)
        for e in edges:
            by[e["sample_id"]]["edges"].append(e)
        for i in incidence:
            by[i["sample_id"]]["inc"].append(i)
        embedder = shared_embedder(params["tricl"].get("text_model"))
        graphs = []
        for sid in sorted(by):
            s = by[sid]
            nt = [node_text(o["label"], o["attributes"], score.get((sid, o["object_id"]), {}),
                            text_p) for o in s["objects"]]
            et = [hyperedge_text(area.get((sid, e["hyperedge_id"])), text_p) for e in s["edges"]]
            row = {o["object_id"]: k for k, o in enumerate(s["objects"])}
            col = {e["hyperedge_id"]: k for k, e in enumerate(s["edges"])}
            index = torch.tensor([[row[i["object_id"]] for i in s["inc"]],
                                  [col[i["hyperedge_id"]] for i in s["inc"]]], dtype=torch.long)
            x = torch.from_numpy(encode_distinct(nt, embedder.encode))
            e = torch.from_numpy(encode_distinct(et, embedder.encode)).reshape(-1, x.size(1))
            graphs.append(make_graph(x, e, index))
        t0, c0 = time.perf_counter(), time.process_time()
        train(graphs, graphs[0].x.size(1), p, progress=False)
        took, cpu = time.perf_counter() - t0, time.process_time() - c0
        load = os.getloadavg()[0]
        print(f"[dataset] default training, {p.epochs} epochs on {len(graphs)} instances "
              f"({sum(g.hyperedge_index.size(1) for g in graphs)} incidences): {took:.1f} s wall, "
              f"{cpu:.1f} s CPU (load average {load:.1f} on {os.cpu_count()} cores; target "
              "<= 120 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
