"""DVC stage evaluate: samples.parquet + plans -> Exec / LCS / Corr, Table 1, agreement."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.errors import run_guarded
from gala_core.pipeline.evaluate import evaluate

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", default="data/samples.parquet")
    ap.add_argument("--out", default="data/eval")
    ap.add_argument("--predictions", default=None,
                    help="data/predictions: also score the planner's predictions per split")
    a = ap.parse_args()
    sys.exit(run_guarded(lambda: evaluate(load_params(), a.samples, a.out,
                                          predictions_dir=a.predictions)))
