"""DVC stage sft-build: samples + objects + G_k -> data/sft/{split}.parquet + InternVL chat files."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.sft_build import sft_build

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--objects", default="data/demo/objects.parquet")
    ap.add_argument("--knowledge", default="data/demo/tricl/knowledge.parquet")
    ap.add_argument("--out", default="data/demo/sft")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("sft-build", a.resources, lambda: sft_build(load_params(benchmark=a.benchmark), a.samples, a.objects, a.knowledge,
                                           a.out)))
