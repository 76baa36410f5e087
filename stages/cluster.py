"""DVC stage cluster: objects.parquet -> hyperedges.parquet + incidence.parquet (DBSCAN)."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.cluster import cluster
from gala_core.pipeline.common import run_stage

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--objects", default="data/demo/objects.parquet")
    ap.add_argument("--hyperedges", default="data/demo/hyperedges.parquet")
    ap.add_argument("--incidence", default="data/demo/incidence.parquet")
    ap.add_argument("--summary", default="data/demo/metrics/cluster.json")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("cluster", a.resources, lambda: cluster(load_params(benchmark=a.benchmark), a.objects, a.hyperedges, a.incidence,
                                         a.summary)))
