"""Stages whose outputs are promised identical across CPU kernel families write the same bytes
under two forced families (``measure/repro_kernels.py``: AVX2 and scalar kernels on one
machine), at the suite's demo sizes. Before float64 embeddings, area-label's confidences and
counterfactual-score's r differed in about 3 % of rows (docs/reproducibility.md)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gala_core.provenance import cpuinfo
from tests.support.paths import REPO_ROOT

pytestmark = pytest.mark.e2e  # two scratch DVC projects

# the embedding stages (every stage before them agrees too: they are in the compared DAG)
ROBUST = ("area-label@demo", "counterfactual-score@demo")


@pytest.mark.skipif("avx2" not in cpuinfo()[1], reason="the CPU has no AVX2 kernels to force")
def test_embedding_stages_byte_identical_across_kernel_families(tmp_path):
    out = tmp_path / "kernels.json"
    proc = subprocess.run([sys.executable, "measure/repro_kernels.py", "--kernels",
                           "avx2,default", "--sizes", "test", "--targets", *ROBUST,
                           "--json", str(out)], cwd=REPO_ROOT, capture_output=True, text=True)
    report = json.loads(out.read_text())
    assert set(report["stages"]) >= {*ROBUST, "prepare@demo", "cluster@demo"}
    assert report["differ"] == [], (report["stages"], proc.stdout, proc.stderr)
    assert proc.returncode == 0
    # the two runs did use different kernels
    assert report["torch_capability"] == {"avx2": "AVX2", "default": "DEFAULT"}
