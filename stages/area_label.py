"""DVC stage area-label: hyperedges.parquet -> areas.parquet + data/metrics/area_label.json."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.area_label import area_label
from gala_core.pipeline.common import run_stage

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--hyperedges", default="data/demo/hyperedges.parquet")
    ap.add_argument("--out", default="data/demo/areas.parquet")
    ap.add_argument("--metrics", default="data/demo/metrics/area_label.json")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("area-label", a.resources, lambda: area_label(load_params(benchmark=a.benchmark), a.samples, a.hyperedges, a.out,
                                            a.metrics)))
