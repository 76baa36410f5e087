"""DVC stage render: samples + objects + hyperedges (+ areas, attribute scores) -> data/render/."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.render import render

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--objects", default="data/demo/objects.parquet")
    ap.add_argument("--hyperedges", default="data/demo/hyperedges.parquet")
    ap.add_argument("--areas", default=None, help="areas.parquet (area labels), optional")
    ap.add_argument("--attribute-scores", default=None,
                    help="attribute_scores.parquet (counterfactual flags), optional")
    ap.add_argument("--out", default="data/demo/render")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("render", a.resources, lambda: render(load_params(benchmark=a.benchmark), a.samples, a.objects, a.hyperedges, a.out,
                                        areas_path=a.areas,
                                        attribute_scores_path=a.attribute_scores)))
