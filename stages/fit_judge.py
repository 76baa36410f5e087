"""DVC stage fit-judge: ActPlan-1K's labelled train plans (its samples.parquet) -> gala_core/resources/corr_judge.json."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.fit_judge import fit_judge_stage

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", default="data/actplan1k/samples.parquet")
    ap.add_argument("--out", default="gala_core/resources/corr_judge.json")
    ap.add_argument("--report", default="data/actplan1k/metrics/fit_judge.json")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    sys.exit(run_stage("fit-judge", a.resources, lambda: fit_judge_stage(load_params(), a.samples, a.out, a.report)))
