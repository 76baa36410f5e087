"""Time a full `dvc repro` through cluster and a second (no-op) one, in a scratch copy.

Prints both wall times and their ratio. Usage:
    python measure/bench_repro_noop.py [--root ../shared/actplan1k] [--target cluster]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
from gala_core.scratch import make_scratch_project  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "actplan1k"))
    ap.add_argument("--target", default="cluster", help="last stage to reproduce")
    args = ap.parse_args()
    root = Path(args.root).resolve()
    with tempfile.TemporaryDirectory() as tmp:
        dest = Path(tmp) / "project"
        env = make_scratch_project(dest, root)
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "dvc", "repro", args.target], cwd=dest,
                           env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    full, noop = times
    print(f"full repro through {args.target}: {full:.2f}s")
    print(f"second (no-op) repro:            {noop:.2f}s")
    print(f"ratio no-op / full:              {noop / full:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
