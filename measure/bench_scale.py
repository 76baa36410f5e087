"""Scale: generated instances through the pipeline's stages, time and peak memory per stage.

For each size (default 1,000 and 10,000 instances) a scratch folder gets a ``params.yaml``
composed with ``benchmark=[demo]`` (its households under ``data/households``), and every stage of
``--stages`` runs with its exact ``dvc.yaml`` command (DVC itself left out, so the numbers are
the stages' own). Peak memory is the child's maximum resident set size (``os.wait4``).
The last table compares sizes: time ratio against the instance ratio (<= 1.0 means the stage
grows at most linearly).

    python measure/bench_scale.py                                  # 1k and 10k, to cluster
    python measure/bench_scale.py --sizes 200 2000 --stages demo-data prepare
    python measure/bench_scale.py --stages demo-data prepare detect cluster area-label \\
        counterfactual-score tricl-encode                             # once those stages exist
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
DEFAULT_STAGES = ("demo-data", "prepare", "detect", "cluster")


def run_stage(cmd: str, cwd: Path, env: dict[str, str]) -> tuple[float, float, float, str]:
    """(wall seconds, CPU seconds, peak RSS in MB, last summary line) of one stage command."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(shlex.split(cmd), cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    out = proc.stdout.read() if proc.stdout else ""
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{cmd} failed ({proc.returncode}):\n{out[-3000:]}")
    lines = [ln for ln in out.replace("\r", "\n").splitlines() if ln.startswith("[")]
    cpu = usage.ru_utime + usage.ru_stime
    return seconds, cpu, usage.ru_maxrss / 1024, lines[-1] if lines else ""


def bench(size: int, stages: list[str], workdir: Path, seed: int) -> list[dict]:
    workdir.mkdir(parents=True, exist_ok=True)
    if not (workdir / "stages").exists():
        (workdir / "stages").symlink_to(REPO / "stages")
    env = {**os.environ, "PYTHONPATH": str(REPO), "HF_HUB_OFFLINE": "1", "YOLO_OFFLINE": "true",
           "TQDM_DISABLE": "1"}
    subprocess.run([sys.executable, "-m", "gala_core.params", "--conf", str(REPO / "conf"),
                    "--out", str(workdir / "params.yaml"), "benchmark=[demo]",
                    f"demo_data.n={size}", f"demo_data.seed={seed}"],
                   cwd=REPO, env=env, check=True, capture_output=True)
    dvc_stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    rows = []
    for stage in stages:
        if stage not in dvc_stages:
            raise SystemExit(f"dvc.yaml has no stage {stage!r}; known: {', '.join(dvc_stages)}")
        # a foreach stage's command for the generated households (prepare@demo, ...)
        body = dvc_stages[stage].get("do", dvc_stages[stage])
        seconds, cpu, peak, line = run_stage(body["cmd"].replace("${key}", "demo"), workdir, env)
        rows.append({"stage": stage, "n": size, "seconds": round(seconds, 2),
                     "cpu_seconds": round(cpu, 2), "peak_mb": round(peak, 1), "summary": line})
        print(f"n={size:>6} {stage:<22} {seconds:8.1f} s wall {cpu:8.1f} s CPU {peak:8.0f} MB  "
              f"{line[:90]}", flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--stages", nargs="+", default=list(DEFAULT_STAGES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the measurements here")
    ap.add_argument("--keep", help="work in this folder instead of a temporary one")
    args = ap.parse_args()
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="gala_scale_"))
    rows = []
    for size in args.sizes:
        rows += bench(size, args.stages, base / f"n{size}", args.seed)
    small, large = min(args.sizes), max(args.sizes)
    # CPU time is the fairer linearity measure on a shared machine (wall time includes waiting)
    print(f"\n| stage | n={small} wall s | n={large} wall s | n={small} CPU s | n={large} CPU s "
          f"| CPU ratio / instance ratio ({large // small}x) | peak MB at n={large} |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    by = {(r["stage"], r["n"]): r for r in rows}
    total_large = 0.0
    for stage in args.stages:
        a, b = by[(stage, small)], by[(stage, large)]
        total_large += b["seconds"]
        ratio = (b["cpu_seconds"] / max(a["cpu_seconds"], 1e-9)) / (large / small)
        print(f"| {stage} | {a['seconds']:.1f} | {b['seconds']:.1f} | {a['cpu_seconds']:.1f} | "
              f"{b['cpu_seconds']:.1f} | {ratio:.2f} | {b['peak_mb']:.0f} |")
    print(f"\ntotal wall at n={large}: {total_large:.1f} s; max peak "
          f"{max(r['peak_mb'] for r in rows if r['n'] == large):.0f} MB")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
