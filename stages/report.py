"""DVC stage report: data/table1/<benchmark>.json of the enabled benchmarks -> data/report/table1.{md,json}."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.report import report

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--parts", default="data/table1")
    ap.add_argument("--out", default="data/report")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("report", a.resources, lambda: report(load_params(), a.parts, a.out)))
