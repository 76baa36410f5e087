"""DVC stage detect: samples.parquet -> objects.parquet (+ per-sample detect report)."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.detect import detect

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--out", default="data/demo/objects.parquet")
    ap.add_argument("--report", default="data/demo/detect_report.parquet")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("detect", a.resources, lambda: detect(load_params(benchmark=a.benchmark), a.samples, a.out, a.report)))
