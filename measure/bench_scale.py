"""Scale: generated instances through the pipeline's stages, time and peak memory per stage.

For each size (default 1,000, 3,000 and 10,000 instances) a scratch folder gets a
``params.yaml`` composed with ``benchmark=[demo]`` (its households under ``data/households``) and
the ``--set`` overrides, and every stage of ``--stages`` (default: the DAG from demo-data through
predict and evaluate) runs with its exact ``dvc.yaml`` command (DVC itself left out, so the
numbers are the stages' own). Peak memory is the child's maximum resident set size
(``os.wait4``). Each stage's growth is its CPU-seconds ratio between the largest and the
smallest size over the instance ratio (<= 1.0: no worse than linear).

The training stages' epochs are a budget the user sets, and cost is linear in them: ``--set``
fixes them at every size (the results file records the overrides), so that the slopes read as
cost per instance. ``--json`` writes the results file (``provenance.write_results``) and a PNG
of time and peak memory against size beside it.

    python measure/bench_scale.py --json results/scale.json \\
        --set benchmarks.demo.tricl.epochs=2 --set +benchmarks.demo.finetune.epochs=2
    python measure/bench_scale.py --sizes 200 2000 --stages demo-data prepare
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
DEFAULT_STAGES = ("demo-data", "prepare", "detect", "cluster", "area-label",
                  "counterfactual-score", "tricl-encode", "sft-build", "finetune", "predict",
                  "evaluate")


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


def bench(size: int, stages: list[str], workdir: Path, seed: int, overrides: list[str],
          on_row=lambda row: None) -> list[dict]:
    workdir.mkdir(parents=True, exist_ok=True)
    if not (workdir / "stages").exists():
        (workdir / "stages").symlink_to(REPO / "stages")
    # GALA_CACHE_DIR=off: every size cold (finetune's feature cache would otherwise serve a
    # size an earlier run already featurised, and the sizes would not compare)
    env = {**os.environ, "PYTHONPATH": str(REPO), "HF_HUB_OFFLINE": "1", "YOLO_OFFLINE": "true",
           "TQDM_DISABLE": "1", "GALA_CACHE_DIR": "off"}
    composed = subprocess.run(
        [sys.executable, "-m", "gala_core.params", "--conf", str(REPO / "conf"), "--out",
         str(workdir / "params.yaml"), "benchmark=[demo]", f"demo_data.n={size}",
         f"demo_data.seed={seed}", *overrides], cwd=REPO, env=env, capture_output=True, text=True)
    if composed.returncode != 0:
        raise SystemExit(f"composing params.yaml with {overrides} failed:\n"
                         f"{composed.stderr.strip().splitlines()[-1]}")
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
        on_row(rows[-1])
    return rows


def reusable(paths: list[str], stages: list[str], seed: int,
             overrides: list[str]) -> dict[int, list[dict]]:
    """size -> its rows from earlier results files measured with the same stages, seed and
    overrides (a file measured otherwise is an error: its rows would not compare)."""
    import json

    out: dict[int, list[dict]] = {}
    for path in paths:
        report = json.loads(Path(path).read_text())
        same = (report.get("overrides"), report.get("seed")) == (overrides, seed)
        if not same or {r["stage"] for r in report["rows"]} != set(stages):
            raise SystemExit(f"{path}: measured with other stages, seed or overrides "
                             f"({report.get('overrides')}, seed {report.get('seed')})")
        for row in report["rows"]:
            out.setdefault(row["n"], []).append(
                dict(row, git_revision=row.get("git_revision", report["git_revision"])))
    return out


def growth(rows: list[dict], sizes: list[int], stages: list[str]) -> dict:
    """Per stage: CPU-seconds ratio largest / smallest size over the instance ratio, peak RSS at
    the largest size; the largest size's total wall time and maximum peak."""
    small, large = min(sizes), max(sizes)
    by = {(r["stage"], r["n"]): r for r in rows}
    out = {}
    for stage in stages:
        a, b = by[(stage, small)], by[(stage, large)]
        ratio = slope = None  # one size: no growth to read
        if large > small:
            ratio = round((b["cpu_seconds"] / max(a["cpu_seconds"], 1e-9)) / (large / small), 3)
            # per-instance slope (CPU s per instance) from the two ends: what a larger run costs
            slope = round((b["cpu_seconds"] - a["cpu_seconds"]) / (large - small), 5)
        out[stage] = {"growth": ratio, "cpu_s_per_instance": slope,
                      "peak_mb_at_largest": b["peak_mb"]}
    return {"stages": out,
            "total_wall_s_at_largest": round(sum(by[(s, large)]["seconds"] for s in stages), 1),
            "max_peak_mb_at_largest": max(by[(s, large)]["peak_mb"] for s in stages)}


def plot(rows: list[dict], stages: list[str], path: Path) -> None:
    """Wall time and peak RSS against instances, one line per stage (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.2))
    for stage in stages:
        mine = sorted((r for r in rows if r["stage"] == stage), key=lambda r: r["n"])
        n = [r["n"] for r in mine]
        ax_t.plot(n, [max(r["seconds"], 0.1) for r in mine], marker="o", label=stage)
        ax_m.plot(n, [r["peak_mb"] / 1024 for r in mine], marker="o", label=stage)
    for ax, label in ((ax_t, "wall seconds"), (ax_m, "peak RSS (GiB)")):
        ax.set_xscale("log")
        ax.set_xlabel("generated instances")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    ax_t.set_yscale("log")
    ax_m.axhline(8, color="grey", linestyle="--", linewidth=1)
    ax_m.legend(fontsize=7, ncol=2)
    fig.suptitle("Generated households through predict and evaluate (bench_scale.py)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000, 10000])
    ap.add_argument("--stages", nargs="+", default=list(DEFAULT_STAGES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the measurements here")
    ap.add_argument("--keep", help="work in this folder instead of a temporary one")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a Hydra override for every size (repeatable)")
    ap.add_argument("--reuse", action="append", default=[], metavar="RESULTS",
                    help="an earlier results file of this script (same stages, seed and "
                         "overrides): its sizes are taken from it with the revision they ran "
                         "at, not rerun (sizes measured by separate runs side by side)")
    args = ap.parse_args()
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="gala_scale_"))
    reused = reusable(args.reuse, args.stages, args.seed, args.set)
    from gala_core.provenance import git_revision, write_results

    # the revision the stages' code is read from when the run starts (each stage command
    # reads the working tree, so a commit during the run is recorded apart, below)
    started = git_revision()
    rows: list[dict] = []

    def on_row(row: dict) -> None:
        rows.append(dict(row, git_revision=started))
        if args.json:  # what a stopped run measured so far, in a file of its own
            write_results(Path(args.json).with_suffix(".partial.json"),
                          {"sizes": sorted(args.sizes), "overrides": args.set,
                           "seed": args.seed, "rows": rows, "complete": False})

    for size in args.sizes:
        if size in reused:
            print(f"n={size:>6} from {reused[size][0]['git_revision']}", flush=True)
            rows += reused[size]
            continue
        bench(size, args.stages, base / f"n{size}", args.seed, args.set, on_row)
    summary = growth(rows, args.sizes, args.stages)
    small, large = min(args.sizes), max(args.sizes)
    print("\n| stage | " + " | ".join(f"n={n} wall s" for n in sorted(args.sizes))
          + f" | CPU ratio / instance ratio ({large // small}x) | peak MB at n={large} |")
    print("|---|" + "---:|" * (len(args.sizes) + 2))
    by = {(r["stage"], r["n"]): r for r in rows}
    for stage in args.stages:
        walls = " | ".join(f"{by[(stage, n)]['seconds']:.1f}" for n in sorted(args.sizes))
        g = summary["stages"][stage]
        ratio = "–" if g["growth"] is None else f"{g['growth']:.2f}"
        print(f"| {stage} | {walls} | {ratio} | {g['peak_mb_at_largest']:.0f} |")
    print(f"\ntotal wall at n={large}: {summary['total_wall_s_at_largest']:.1f} s; max peak "
          f"{summary['max_peak_mb_at_largest']:.0f} MB")
    if args.json:
        ended = git_revision()
        changed = {"revision_changed_during_run": [started, ended]} if ended != started else {}
        write_results(args.json, {"sizes": sorted(args.sizes), "overrides": args.set,
                                  "seed": args.seed, "rows": rows, "complete": True,
                                  **changed, **summary})
        Path(args.json).with_suffix(".partial.json").unlink(missing_ok=True)
        plot(rows, args.stages, Path(args.json).with_suffix(".png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
