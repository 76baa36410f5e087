"""DVC stage predict: finetuned planner + retrieval baseline -> data/predictions/{split}.parquet."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.predict import predict

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--sft", default="data/demo/sft")
    ap.add_argument("--objects", default="data/demo/objects.parquet")
    # Step 1's other artifacts: read only for a planner trained jointly with TriCL
    ap.add_argument("--hyperedges", default="data/demo/hyperedges.parquet")
    ap.add_argument("--incidence", default="data/demo/incidence.parquet")
    ap.add_argument("--areas", default="data/demo/areas.parquet")
    ap.add_argument("--scores", default="data/demo/attribute_scores.parquet")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--model", default="data/demo/finetune/model")
    ap.add_argument("--out", default="data/demo/predictions")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    graphs = {name: getattr(a, name) for name in ("objects", "hyperedges", "incidence", "areas",
                                                   "scores", "samples")}
    sys.exit(run_stage("predict", a.resources, lambda: predict(
        load_params(benchmark=a.benchmark), a.sft, a.objects, a.model, a.out, graphs=graphs)))
