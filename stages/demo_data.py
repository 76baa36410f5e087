"""DVC stage demo-data: params demo_data -> data/demo (generated ActPlan-1K-layout households)."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.demo_data import demo_data

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="data/households")
    ap.add_argument("--summary", default="data/metrics/demo_data.json")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("demo-data", a.resources, lambda: demo_data(load_params(), a.out, a.summary)))
