"""DVC stage tricl-encode: Step 1's labelled hypergraphs -> TriCL embeddings, G_k, probe."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.tricl_encode import tricl_encode

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--objects", default="data/demo/objects.parquet")
    ap.add_argument("--hyperedges", default="data/demo/hyperedges.parquet")
    ap.add_argument("--incidence", default="data/demo/incidence.parquet")
    ap.add_argument("--areas", default="data/demo/areas.parquet")
    ap.add_argument("--scores", default="data/demo/attribute_scores.parquet")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--out", default="data/demo/tricl")
    ap.add_argument("--summary", default="data/demo/metrics/tricl.json")
    ap.add_argument("--checkpoint", default=None,
                    help="encode with this trained encoder instead of training (refused when "
                         "it was trained with other tricl params)")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("tricl-encode", a.resources, lambda: tricl_encode(
        load_params(benchmark=a.benchmark), a.objects, a.hyperedges, a.incidence, a.areas, a.scores, a.samples,
        a.out, a.summary, checkpoint_in=a.checkpoint)))
