"""DVC stage counterfactual-score: objects.parquet -> attribute_scores.parquet + metrics."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.counterfactual_score import counterfactual_score

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--objects", default="data/demo/objects.parquet")
    ap.add_argument("--out", default="data/demo/attribute_scores.parquet")
    ap.add_argument("--metrics", default="data/demo/metrics/counterfactual.json")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("counterfactual-score", a.resources, lambda: counterfactual_score(load_params(benchmark=a.benchmark), a.samples, a.objects, a.out,
                                                      a.metrics)))
