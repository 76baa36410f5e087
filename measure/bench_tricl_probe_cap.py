"""Choose ``tricl.probe.max_fit_nodes`` on train: the room probe's accuracy against its fit cap.

Reads a finished tricl-encode output of a benchmark (``data/<b>/tricl/node_embeddings.parquet``
and ``data/<b>/samples.parquet``) and reruns the stage's room probe (TriCL node embeddings and
raw text embeddings) with each cap of ``--caps`` (0: uncapped, the full fits), reporting the
activity-grouped CV accuracy inside train (what chooses: the smallest cap within
``--tolerance`` of the uncapped CV accuracy for both probes), the other splits' accuracies
(reported, never used to choose) and CPU seconds. Usage:

    python measure/bench_tricl_probe_cap.py --data data/alfred --caps 0 2000 4000 8000 16000 \\
        32000 --json results/tricl_probe_cap.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def node_labels(data: Path):
    """(rooms, splits, activities) of every node row of ``node_embeddings.parquet``."""
    import pyarrow.parquet as pq

    from gala_core.data import schema
    from gala_core.data.io import read_table
    from gala_core.pipeline.tricl_encode import sample_rooms

    nodes = pq.read_table(data / "tricl" / "node_embeddings.parquet",
                          columns=["sample_id", "object_id", "split"]).to_pylist()
    samples = {s["sample_id"]: s for s in read_table(data / "samples.parquet",
                                                     schema.SAMPLES).to_pylist()}
    rooms_of = {sid: sample_rooms(s) for sid, s in samples.items()}
    rooms = []
    for r in nodes:
        by_name, scene = rooms_of[r["sample_id"]]
        rooms.append(by_name[r["object_id"]] if r["object_id"] in by_name else scene)
    return rooms, [r["split"] for r in nodes], [samples[r["sample_id"]]["activity"]
                                                for r in nodes]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a benchmark's artifact folder")
    ap.add_argument("--benchmark", default="alfred", help="its tricl.probe settings (conf/)")
    ap.add_argument("--caps", type=int, nargs="+", default=[0, 2000, 4000, 8000, 16000, 32000])
    ap.add_argument("--tolerance", type=float, default=0.005)
    ap.add_argument("--seed", type=int, default=0, help="tricl.seed (the cap's sample)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import pyarrow.parquet as pq

    from gala_core.params import benchmark_params
    from gala_core.tricl.features import scan_column
    from gala_core.tricl.probe import Features, probe_accuracy
    from gala_core.tricl.settings import tricl_params

    probe = tricl_params(benchmark_params(args.benchmark)).probe
    probe_kw = {k: probe[k] for k in ("C", "folds", "max_iter")}

    data = Path(args.data)
    path = data / "tricl" / "node_embeddings.parquet"
    rooms, splits, groups = node_labels(data)
    text = pq.read_table(path, columns=["text_emb"])["text_emb"].combine_chunks()
    text = text.flatten().to_numpy().reshape(len(text), -1)
    features = {"tricl": lambda: Features(scan=lambda: scan_column(path, "node_emb")),
                "text": lambda: Features(text)}
    report: dict = {"data": str(data), "tolerance": args.tolerance, "caps": {}}
    for cap in args.caps:
        row = {}
        for name, make in features.items():
            t0 = time.process_time()
            r = probe_accuracy(make(), rooms, splits, groups, max_fit_nodes=cap,
                               seed=args.seed, **probe_kw)
            row[name] = {split: r[split]["accuracy"] for split in r}
            row[name]["C"] = r["train_cv"]["C"]
            row[name]["cpu_s"] = round(time.process_time() - t0, 1)
        report["caps"][str(cap)] = row
        print(f"cap {cap}: " + "; ".join(f"{k} train_cv {v['train_cv']} val {v.get('val')} "
                                        f"({v['cpu_s']} CPU s)" for k, v in row.items()),
              flush=True)
    full = report["caps"].get("0")
    if full:
        ok = [c for c in args.caps if c and all(
            abs(report["caps"][str(c)][k]["train_cv"] - full[k]["train_cv"]) <= args.tolerance
            for k in features)]
        report["chosen"] = min(ok) if ok else 0
        print(f"chosen on train: max_fit_nodes {report['chosen']}")
    if args.json:
        from gala_core.provenance import write_results

        write_results(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
