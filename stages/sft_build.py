"""DVC stage sft-build: samples + objects + G_k -> data/sft/{split}.parquet + InternVL chat files."""

import argparse
import sys

from gala_core.config import load_params
from gala_core.errors import run_guarded
from gala_core.pipeline.sft_build import sft_build

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", default="data/samples.parquet")
    ap.add_argument("--objects", default="data/objects.parquet")
    ap.add_argument("--knowledge", default="data/tricl/knowledge.parquet")
    ap.add_argument("--out", default="data/sft")
    a = ap.parse_args()
    sys.exit(run_guarded(lambda: sft_build(load_params(), a.samples, a.objects, a.knowledge,
                                           a.out)))
