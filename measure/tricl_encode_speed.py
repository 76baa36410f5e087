"""tricl-encode before and after the byte-identical speed-ups (issue 28): wall, CPU, peak RSS
and the stage's own phases, and a byte-for-byte comparison of every output.

Runs ``stages/tricl_encode.py`` three times on the same Step 1 artifacts, each under
``/usr/bin/time -v`` in its own process:

1. **before**: the code of ``--before`` (a revision, exported with ``git archive``), or a run
   folder this script made before (``--before-dir``: its outputs and logs are read again);
2. **after (cold)**: this checkout, into an empty out dir with an empty embedding store
   (``GALA_CACHE_DIR``; 1 gets one too): a fresh clone on a fresh machine, nothing cached;
3. **after (warm)**: this checkout again into the same out dir, its ``.cache`` and the store in
   place (a rerun on unchanged inputs and texts, as a Table 2 cell that changes TriCL's params
   alone).

The four Parquet files, ``encoder.pt`` and the metrics JSON of 2 and 3 must equal 1's bytes.
It also measures the import floor: the peak RSS of a process that only imports what the stage
imports (with and without sentence-transformers, which only a cache miss needs). The load
average is written beside each timing: the machine is shared, so CPU seconds are the more
robust figure.

    python measure/tricl_encode_speed.py --inputs DIR --params PARAMS.yaml --benchmark alfred \\
        --before a7da00f [--before-dir RUN] [--work /tmp/tricl-speed] \\
        [--out results/tricl_encode_speed.json]

``--inputs`` holds objects, hyperedges, incidence, areas, attribute_scores and samples
.parquet (``dvc repro counterfactual-score@<benchmark>``); ``--params`` a params.yaml that
enables the benchmark (the stage reads it from its working directory).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]

INPUTS = ("objects", "hyperedges", "incidence", "areas", "attribute_scores", "samples")
OUTPUTS = ("node_embeddings.parquet", "hyperedge_embeddings.parquet", "membership.parquet",
           "knowledge.parquet", "encoder.pt")
TARGET_WALL_S, TARGET_RSS_GB = 180.0, 2.0
_PHASE = re.compile(r"(\w+) ([\d.]+)s \(([\d.]+)s CPU(?:, [\d.]+s CPU/epoch)?(?:, peak ([\d.]+) GB)?\)")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fresh_store(path: Path) -> Path:
    """An empty embedding store folder (``GALA_CACHE_DIR``): a cold run embeds every text."""
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    return path


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def run_stage(code: Path, inputs: Path, params: Path, benchmark: str, run_dir: Path,
              store: Path) -> None:
    """One run of the stage of ``code`` under /usr/bin/time -v into ``run_dir`` (its working
    directory holds ``params``; outputs under ``run_dir/tricl``), with the embedding store
    ``store`` (``GALA_CACHE_DIR``: an empty folder is a fresh machine's)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy(params, run_dir / "params.yaml")
    args = [sys.executable, str(code / "stages" / "tricl_encode.py"), "--benchmark", benchmark]
    for name, flag in zip(INPUTS, ("--objects", "--hyperedges", "--incidence", "--areas",
                                   "--scores", "--samples")):
        args += [flag, str(inputs / f"{name}.parquet")]
    args += ["--out", str(run_dir / "tricl"), "--summary", str(run_dir / "tricl.json"),
             "--resources", str(run_dir / "resources.json")]
    env = {**os.environ, "PYTHONPATH": str(code), "HF_HUB_OFFLINE": "1",
           "GALA_CACHE_DIR": str(store)}
    (run_dir / "load_before.txt").write_text(f"{load_average()}\n")
    with (run_dir / "log.txt").open("w") as out, (run_dir / "err.txt").open("w") as err:
        subprocess.run(["/usr/bin/time", "-v", *args], cwd=run_dir, env=env, stdout=out,
                       stderr=err, check=True)
    (run_dir / "load_after.txt").write_text(f"{load_average()}\n")


def read_run(run_dir: Path) -> dict:
    """A run's figures: /usr/bin/time's wall, CPU and peak RSS, the stage's phases (from its
    summary line), the load average around it, and the sha256 of every output."""
    err = (run_dir / "err.txt").read_text(errors="replace")

    def field(label: str) -> str:
        found = re.search(rf"{re.escape(label)}: (.+)", err)
        if found is None:
            raise SystemExit(f"{run_dir / 'err.txt'}: no '{label}' (not a /usr/bin/time -v log)")
        return found.group(1).strip()

    parts = [float(x) for x in field("Elapsed (wall clock) time (h:mm:ss or m:ss)").split(":")]
    wall = sum(x * 60 ** k for k, x in enumerate(reversed(parts)))
    summary = [line for line in (run_dir / "log.txt").read_text().splitlines()
               if line.startswith("[tricl-encode]")]
    phases = {}
    if summary:
        tail = summary[-1].rsplit(": ", 1)[-1]
        for name, w, c, rss in _PHASE.findall(tail):
            phases[name] = {"wall_s": float(w), "cpu_s": float(c),
                            **({"peak_rss_gb": float(rss)} if rss else {})}
    return {"wall_s": round(wall, 1),
            "cpu_s": round(float(field("User time (seconds)"))
                           + float(field("System time (seconds)")), 1),
            "peak_rss_gb": round(int(field("Maximum resident set size (kbytes)")) / 2 ** 20, 3),
            "load_average_before": (run_dir / "load_before.txt").read_text().strip(),
            "load_average_after": (run_dir / "load_after.txt").read_text().strip(),
            "text_model_loaded": "Loading weights" in err,
            "phases": phases,
            "sha256": {name: sha256(run_dir / "tricl" / name) for name in OUTPUTS}
            | {"metrics": sha256(run_dir / "tricl.json")}}


def import_floor(code: Path) -> dict[str, float]:
    """Peak RSS (GB) of a process that only imports what the stage imports."""
    out = {}
    for name, modules in (("torch", "torch"),
                          ("stage", "gala_core.pipeline.tricl_encode, gala_core.tricl.train, "
                                    "gala_core.tricl.probe, sklearn.linear_model, "
                                    "sklearn.decomposition, dvclive"),
                          ("stage_and_text_model", "gala_core.pipeline.tricl_encode, "
                                                   "gala_core.tricl.train, sklearn.linear_model, "
                                                   "sklearn.decomposition, dvclive, "
                                                   "sentence_transformers")):
        code_line = (f"import resource, {modules}; "
                     "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
        kb = subprocess.run([sys.executable, "-c", code_line], env={
            **os.environ, "PYTHONPATH": str(code)}, capture_output=True, text=True,
            check=True).stdout.split()[-1]
        out[name] = round(int(kb) / 2 ** 20, 3)
    return out


def main() -> int:
    from gala_core.provenance import git_revision, write_results

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inputs", type=Path, required=True)
    ap.add_argument("--params", type=Path, required=True)
    ap.add_argument("--benchmark", required=True)
    ap.add_argument("--before", required=True, help="the revision before the speed-ups")
    ap.add_argument("--before-dir", type=Path, default=None,
                    help="a run folder of --before that this script made already")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "tricl-speed")
    ap.add_argument("--out", type=Path, default=REPO_ROOT / "results" / "tricl_encode_speed.json")
    a = ap.parse_args()
    for name in INPUTS:
        if not (a.inputs / f"{name}.parquet").is_file():
            raise SystemExit(f"{a.inputs / (name + '.parquet')}: missing (run the DAG up to "
                             "counterfactual-score)")
    before_dir = a.before_dir
    if before_dir is None:
        code = a.work / "before-code"
        shutil.rmtree(code, ignore_errors=True)
        code.mkdir(parents=True)
        archive = subprocess.run(["git", "archive", a.before], cwd=REPO_ROOT,
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(code)], input=archive, check=True)
        before_dir = a.work / "before"
        shutil.rmtree(before_dir, ignore_errors=True)
        run_stage(code, a.inputs, a.params, a.benchmark, before_dir,
                  fresh_store(a.work / "store-before"))
    after_dir = a.work / "after"
    shutil.rmtree(after_dir, ignore_errors=True)
    store = fresh_store(a.work / "store-after")
    run_stage(REPO_ROOT, a.inputs, a.params, a.benchmark, after_dir, store)
    cold = read_run(after_dir)
    run_stage(REPO_ROOT, a.inputs, a.params, a.benchmark, after_dir, store)
    warm = read_run(after_dir)
    before = read_run(before_dir)
    identical = {run: {name: digest == before["sha256"][name]
                       for name, digest in figures["sha256"].items()}
                 for run, figures in (("after_cold", cold), ("after_warm", warm))}
    report = {
        "benchmark": a.benchmark,
        "before_revision": subprocess.run(["git", "rev-parse", a.before], cwd=REPO_ROOT,
                                          capture_output=True, text=True).stdout.strip(),
        "after_revision": git_revision(),
        "inputs_sha256": {name: sha256(a.inputs / f"{name}.parquet") for name in INPUTS},
        "targets": {"wall_s": TARGET_WALL_S, "peak_rss_gb": TARGET_RSS_GB},
        "before": before, "after_cold": cold, "after_warm": warm,
        "byte_identical_to_before": identical,
        "all_byte_identical": all(all(v.values()) for v in identical.values()),
        "import_floor_peak_rss_gb": import_floor(REPO_ROOT),
    }
    write_results(a.out, report)
    for run in ("before", "after_cold", "after_warm"):
        f = report[run]
        print(f"{run:11s} wall {f['wall_s']:6.1f}s  CPU {f['cpu_s']:6.1f}s  peak RSS "
              f"{f['peak_rss_gb']:.2f} GB  load {f['load_average_before']}")
    print(f"byte-identical: {report['all_byte_identical']}; wrote {a.out}")
    return 0 if report["all_byte_identical"] else 1


if __name__ == "__main__":
    sys.exit(main())
