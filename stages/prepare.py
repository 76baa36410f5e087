"""DVC stage prepare: dataset.root -> samples.parquet (one row per instance)."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.prepare import prepare

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--out", default="data/demo/samples.parquet")
    ap.add_argument("--summary", default="data/demo/metrics/prepare.json")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("prepare", a.resources, lambda: prepare(load_params(benchmark=a.benchmark), a.out, a.summary)))
