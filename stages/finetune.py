"""DVC stage finetune: data/sft/train.parquet -> data/finetune/ (tiny on CPU, internvl on GPUs).

With finetune.launcher set to an accelerate config, the stage re-runs this script under
`accelerate launch` (one node x N GPUs, or several nodes with DeepSpeed ZeRO-3).
"""

import argparse
import sys

from gala_core.config import load_params
from gala_core.errors import run_guarded
from gala_core.pipeline.finetune import finetune

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--sft", default="data/demo/sft")
    ap.add_argument("--out", default="data/demo/finetune")
    ap.add_argument("--metrics", default="data/demo/metrics/finetune.json")
    a = ap.parse_args()
    sys.exit(run_guarded(lambda: finetune(
        load_params(benchmark=a.benchmark), a.sft, a.out, a.metrics, script=__file__,
        script_args=["--benchmark", a.benchmark, "--sft", a.sft, "--out", a.out, "--metrics", a.metrics])))
