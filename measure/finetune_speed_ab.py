"""``finetune@alfred`` at two revisions, interleaved: wall seconds with a cold and a warm
feature cache, and the candidate's ratio to the baseline.

This machine's speed drifts by 20-30 % between minutes (a 2048^2 matrix multiply measured 110
to 146 GFLOP/s three times in a row), so timings taken at different times say little about a
change. Here each round runs the baseline and the candidate back to back (the order swapped
every round), each in its own clone of this repository at its revision, on the same ALFRED
train records (``<data>/sft/train.parquet``, e.g. a ``measure/bench_alfred_dag.py --out``
workspace), through that revision's own ``measure/bench_alfred_dag.py --stages finetune``:

- ``cold``: a fresh ``GALA_CACHE_DIR`` holding only a copy of ``--text-store`` (the sentence
  embeddings the DAG's earlier stages leave in the cache), so the run featurises from scratch;
- ``warm``: the same folder again, its features now cached; no checkpoint is resumed.

Before each run a matrix-multiply reference records the machine's speed at that moment.
Usage:

    python measure/finetune_speed_ab.py --baseline a2e5c22 --data runs/alfred \\
        --text-store ~/.cache/gala/text-embeddings --rounds 2 \\
        --json results/alfred_finetune_speed_ab.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FEATURISED = re.compile(r"(\d+) examples featurised in ([0-9.]+)s")


def gflops_now(threads: int) -> float:
    """The machine's speed at this moment: GFLOP/s of a 2048^2 float32 matrix multiply."""
    import torch

    torch.set_num_threads(threads)
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    for _ in range(2):
        a @ b
    t = time.perf_counter()
    for _ in range(10):
        a @ b
    return round(2 * 2048 ** 3 * 10 / (time.perf_counter() - t) / 1e9, 1)


def clone_at(rev: str, into: Path) -> str:
    """A clone of this repository at ``rev``; returns the full commit."""
    subprocess.run(["git", "clone", "-q", str(REPO), str(into)], check=True)
    subprocess.run(["git", "-C", str(into), "checkout", "-q", rev], check=True)
    return subprocess.run(["git", "-C", str(into), "rev-parse", "HEAD"], check=True,
                          capture_output=True, text=True).stdout.strip()


def run_once(clone: Path, data: Path, cache: Path, threads: int, root: str) -> dict:
    """One ``finetune`` stage of ``clone``'s code on ``data``'s records, cache ``cache``."""
    work = cache.parent / f"work-{clone.name}"
    shutil.rmtree(work, ignore_errors=True)
    (work / "sft").mkdir(parents=True)
    shutil.copy2(data / "sft" / "train.parquet", work / "sft" / "train.parquet")
    out_json = work / "times.json"
    env = {**os.environ, "GALA_CACHE_DIR": str(cache), "HF_HUB_OFFLINE": "1",
           "PYTHONPATH": str(clone)}
    proc = subprocess.run(
        [sys.executable, str(clone / "measure" / "bench_alfred_dag.py"), "--threads",
         str(threads), "--root", root, "--out", str(work), "--stages", "finetune",
         "--json", str(out_json)], env=env, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{clone.name}: bench_alfred_dag.py failed:\n{proc.stderr[-3000:]}")
    found = FEATURISED.search(proc.stdout + proc.stderr)
    stage = json.loads(out_json.read_text())["stages"]["finetune"]
    return {"wall_s": stage["wall_s"], "cpu_s": stage["cpu_s"],
            "featurise_s": float(found.group(2)) if found else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare against")
    ap.add_argument("--candidate", default="HEAD")
    ap.add_argument("--data", required=True, help="an ALFRED workspace with sft/train.parquet")
    ap.add_argument("--text-store", required=True,
                    help="a GALA_CACHE_DIR's text-embeddings folder (copied into each cold cache)")
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "alfred"))
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    data = Path(args.data).resolve()
    if not (data / "sft" / "train.parquet").is_file():
        raise SystemExit(f"--data {data}: no sft/train.parquet there")
    store = Path(args.text_store).expanduser().resolve()
    if not store.is_dir():
        raise SystemExit(f"--text-store {store}: not a folder")

    runs = []
    with tempfile.TemporaryDirectory(prefix="ft-ab-") as tmp:
        tmp = Path(tmp)
        revs = {}
        for name, rev in (("baseline", args.baseline), ("candidate", args.candidate)):
            revs[name] = clone_at(rev, tmp / name)
        for round_ in range(args.rounds):
            order = ["baseline", "candidate"] if round_ % 2 == 0 else ["candidate", "baseline"]
            for name in order:
                cache = tmp / f"cache-{name}-{round_}"
                shutil.rmtree(cache, ignore_errors=True)
                cache.mkdir()
                shutil.copytree(store, cache / "text-embeddings")
                for mode in ("cold", "warm"):
                    speed = gflops_now(args.threads)
                    run = run_once(tmp / name, data, cache, args.threads, args.root)
                    runs.append({"round": round_, "revision": name, "mode": mode,
                                 "reference_gflops": speed, **run})
                    print(f"round {round_} {name:9s} {mode}: {run['wall_s']:.1f} s "
                          f"(featurise {run['featurise_s']} s; machine {speed} GFLOP/s)",
                          flush=True)

    summary = {}
    for mode in ("cold", "warm"):
        med = {name: statistics.median(r["wall_s"] for r in runs
                                       if r["revision"] == name and r["mode"] == mode)
               for name in ("baseline", "candidate")}
        summary[mode] = {"baseline_median_s": med["baseline"],
                         "candidate_median_s": med["candidate"],
                         "ratio": round(med["candidate"] / med["baseline"], 3)}
        print(f"{mode}: baseline {med['baseline']:.1f} s, candidate {med['candidate']:.1f} s, "
              f"ratio {summary[mode]['ratio']}")
    if args.json:
        from gala_core.provenance import write_results

        write_results(args.json, {"revisions": revs, "rounds": args.rounds,
                                  "threads": args.threads, "runs": runs, "summary": summary})
    return 0


if __name__ == "__main__":
    sys.exit(main())
