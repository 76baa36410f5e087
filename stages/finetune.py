"""DVC stage finetune: data/sft/train.parquet -> data/finetune/ (tiny on CPU, internvl on GPUs).

With finetune.launcher set to an accelerate config, the stage re-runs this script under
`accelerate launch` (one node x N GPUs, or several nodes with DeepSpeed ZeRO-3). On several
nodes, node 0 runs `dvc exp run` and every other node `python stages/finetune.py --worker`
(waits for node 0's launch, then joins it; docs/gpu.md).
"""

import argparse
import sys

from gala_core.config import load_params
from gala_core.pipeline.common import run_stage
from gala_core.pipeline.finetune import finetune, run_worker

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--benchmark", default=None, help="the benchmarks.<name> it runs on")
    ap.add_argument("--sft", default="data/demo/sft")
    ap.add_argument("--out", default="data/demo/finetune")
    ap.add_argument("--metrics", default="data/demo/metrics/finetune.json")
    # Step 1's artifacts and TriCL's encoder: read under finetune.joint.enabled only
    ap.add_argument("--objects", default="data/demo/objects.parquet")
    ap.add_argument("--hyperedges", default="data/demo/hyperedges.parquet")
    ap.add_argument("--incidence", default="data/demo/incidence.parquet")
    ap.add_argument("--areas", default="data/demo/areas.parquet")
    ap.add_argument("--scores", default="data/demo/attribute_scores.parquet")
    ap.add_argument("--samples", default="data/demo/samples.parquet")
    ap.add_argument("--tricl-encoder", default="data/demo/tricl/encoder.pt")
    ap.add_argument("--worker", action="store_true",
                    help="a non-main node of a multi-node run: wait for node 0, then join it")
    ap.add_argument("--wait", type=float, default=6 * 3600,
                    help="--worker: seconds to wait for node 0's launch")
    ap.add_argument("--resources", default=None,
                    help="write the stage's wall / CPU seconds and peak RSS here (JSON)")
    a = ap.parse_args()
    if a.worker:
        sys.exit(run_stage("finetune", a.resources, lambda: run_worker(a.out, __file__, a.wait)))
    graphs = {name: getattr(a, name) for name in ("objects", "hyperedges", "incidence", "areas",
                                                   "scores", "samples")}
    sys.exit(run_stage("finetune", a.resources, lambda: finetune(
        load_params(benchmark=a.benchmark), a.sft, a.out, a.metrics, script=__file__,
        script_args=(["--benchmark", a.benchmark] if a.benchmark else [])
        + ["--sft", a.sft, "--out", a.out, "--metrics", a.metrics]
        + [arg for name, path in graphs.items() for arg in (f"--{name}", path)]
        + ["--tricl-encoder", a.tricl_encoder],
        graphs=graphs, tricl_checkpoint=a.tricl_encoder)))
