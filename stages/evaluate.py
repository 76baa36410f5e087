"""DVC stage evaluate: samples.parquet + plans -> Exec / LCS / Corr, Table 1, agreement."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.evaluate import evaluate

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--out", default="data/demo/eval")
    ap.add_argument("--predictions", default=None,
                    help="data/predictions: also score the planner's predictions per split")
    ap.add_argument("--part", default=None, help="data/table1/<benchmark>.json (Table 1 cells)")
    ap.add_argument("--headline", default=None, help="headline metrics JSON (dvc metrics)")
    for kind in ("counterfactual", "tricl", "area_label"):
        ap.add_argument(f"--{kind.replace('_', '-')}-metrics", default=None,
                        help=f"the {kind} stage's metrics JSON, for the headline")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    stage_metrics = {k: getattr(a, f"{k}_metrics") for k in ("counterfactual", "tricl",
                                                             "area_label")
                     if getattr(a, f"{k}_metrics")}
    sys.exit(run_stage("evaluate", a.resources, lambda: evaluate(load_params(benchmark=a.benchmark), a.samples, a.out,
                                          predictions_dir=a.predictions,
                                          part_out=a.part, headline_out=a.headline,
                                          stage_metrics=stage_metrics)))
