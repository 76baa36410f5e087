"""DVC stage report: data/table1/<benchmark>.json of the enabled benchmarks -> data/report/table1.{md,json}."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.errors import run_guarded
from gala_core.pipeline.report import report

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--parts", default="data/table1")
    ap.add_argument("--out", default="data/report")
    a = ap.parse_args()
    sys.exit(run_guarded(lambda: report(load_params(), a.parts, a.out)))
