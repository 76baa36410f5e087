"""Does G_k's refinement move anything once it reads D's masked scores? Chosen on train.

Runs the tricl-encode stage function twice on one benchmark's Step 1 artifacts, with
``tricl.knowledge.scores`` unmasked (the default) and masked (each node scored with its own
incidences hidden, ``gala_core/tricl/masked.py``), everything else as conf/ sets it. The stage
chooses the refinement rule on train (object-level area accuracy against the benchmark's
reference rooms; the choice's estimate out of fold by activity) and scores the chosen rule on
the other splits; this script records both runs' reports (val as the stage computes it, once,
nothing chosen on it) and how many nodes each moved.

    python measure/tricl_masked_refine.py --benchmark demo --data /path/to/data/demo \\
        --json results/tricl_masked_refine_demo.json --work /tmp/refine
"""

from __future__ import annotations

import argparse
import resource
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--benchmark", default="demo")
    ap.add_argument("--data", required=True, help="the benchmark's data folder (Step 1's files)")
    ap.add_argument("--json", required=True)
    ap.add_argument("--work", required=True, help="scratch folder for the two runs' outputs")
    ap.add_argument("--cache", default=None, help="a tricl-encode .cache folder to start from "
                                                  "(E_θ's table of texts)")
    args = ap.parse_args()

    from gala_core.params import benchmark_params
    from gala_core.pipeline.tricl_encode import tricl_encode
    from gala_core.provenance import require_clean, write_results
    from gala_core.tricl.instances import input_paths

    revision = require_clean(REPO, "measure/tricl_masked_refine.py")
    data, work = Path(args.data), Path(args.work)
    paths = list(input_paths(data).values())
    report: dict = {"benchmark": args.benchmark, "revision_measured": revision, "runs": {}}
    c0 = time.process_time()
    for mode in ("unmasked", "masked"):
        params = benchmark_params(args.benchmark)
        params["tricl"]["knowledge"]["scores"] = mode
        out = work / mode
        if args.cache and not (out / ".cache").exists():
            shutil.copytree(args.cache, out / ".cache")
        metrics = tricl_encode(params, *paths, out, None, progress=False)
        know = metrics["knowledge"]
        ref = know["refinement"]
        report["runs"][mode] = {
            "rule": ref["rule"],
            "train": {k: ref["fit"][k] for k in ("before", "after_oof", "after_in_sample",
                                                 "objects", "folds")},
            "candidates_distinct_accuracy": sorted({r[-1] for r in ref["fit"]["by_rule"]}),
            "other_splits": {k: v for k, v in ref.items() if isinstance(v, dict) and k != "fit"},
            "moved": know["moved"], "merged": know["merged"],
            "areas": [know["areas_before"], know["areas_after"]]}
        print(f"{mode}: {report['runs'][mode]}", file=sys.stderr, flush=True)
    report["cpu_s"] = round(time.process_time() - c0, 1)
    report["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    write_results(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
