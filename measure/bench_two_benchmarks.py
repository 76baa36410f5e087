"""The paper's two benchmarks through the whole DAG, timed, and Table 1 as a results file.

Makes a scratch copy of the project (a fresh git + DVC repo, nothing cached), runs the README's
command ``dvc exp run -S 'benchmark=[actplan1k,alfred]'`` in it, times every stage from DVC's
own output, checks that a second ``dvc repro`` is a no-op, and writes

- ``results/table1.md`` and ``results/table1.json``: the report stage's Table 1 with the git
  revision of this checkout, the params hash, the wall times and each benchmark's headline
  (``meta.headlines``: the judge's agreement with people on val, the Step 1-2 evidence);
- ``results/two_benchmarks_timing.json``: wall seconds per stage and in all, and each stage's
  own resource record (wall and CPU seconds, peak RSS: ``data/<b>/metrics/resources/``).

It refuses a checkout with uncommitted changes to tracked files (``--allow-dirty`` runs anyway,
and the results then say ``+dirty``): a committed Table 1 names the clean revision it ran at.

    python measure/bench_two_benchmarks.py            # ~30-45 min on 2 cores
    python measure/bench_two_benchmarks.py --keep /tmp/gala-both   # keep the scratch repo
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
from gala_core.provenance import stamp, write_results  # noqa: E402
from gala_core.scratch import make_scratch_project, stage_resources, timed_dvc  # noqa: E402


def resources_md(resources: dict[str, dict]) -> str:
    lines = ["", "| stage | wall s | CPU s | peak RSS MB |", "|---|---:|---:|---:|"]
    lines += [f"| {name} | {r.get('wall_s', '')} | {r.get('cpu_s', '')} | "
              f"{r.get('peak_rss_mb', '')} |" for name, r in resources.items()]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actplan1k", default=str(REPO.parent / "shared" / "actplan1k"))
    ap.add_argument("--alfred", default=str(REPO.parent / "shared" / "alfred"))
    ap.add_argument("--keep", default=None, help="folder for the scratch repo (kept)")
    ap.add_argument("--out", default=str(REPO / "results"))
    ap.add_argument("--allow-dirty", action="store_true")
    ap.add_argument("--warm-cache", action="store_true",
                    help="use this user's embedding store (GALA_CACHE_DIR) instead of an empty "
                         "one: the timings are then not a fresh machine's")
    args = ap.parse_args()
    # the revision the copy is made from, read now: a commit made while the run goes on (its
    # ~25 min) is not the code it ran
    source = stamp()
    if source["git_revision"].endswith("+dirty") and not args.allow_dirty:
        raise SystemExit("uncommitted changes to tracked files: commit them first (a results "
                         "file names the clean revision it ran at), or pass --allow-dirty")
    dest = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="gala-both-"))
    if dest.exists() and any(dest.iterdir()):
        shutil.rmtree(dest)
    dest.mkdir(parents=True, exist_ok=True)
    store_dir = None
    try:
        env = make_scratch_project(dest, {"actplan1k": Path(args.actplan1k).resolve(),
                                          "alfred": Path(args.alfred).resolve()}, default=False)
        env = {**env, "HF_HUB_OFFLINE": "1", "YOLO_OFFLINE": "true"}
        # a fresh machine has no embedding store: an empty one, removed at the end
        store = "warm (this user's GALA_CACHE_DIR)" if args.warm_cache else "cold (empty)"
        if not args.warm_cache:
            env["GALA_CACHE_DIR"] = store_dir = tempfile.mkdtemp(prefix="gala-store-")
        stages, total = timed_dvc(["exp", "run", "-S", "benchmark=[actplan1k,alfred]"], dest,
                                  env)
        noop = subprocess.run([sys.executable, "-m", "dvc", "repro"], cwd=dest, env=env,
                              capture_output=True, text=True)
        second_is_noop = noop.returncode == 0 and "Running stage" not in noop.stdout
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        table = json.loads((dest / "data/report/table1.json").read_text())
        meta = {**source, "params_hash": table["params_hash"],
                "command": "dvc exp run -S 'benchmark=[actplan1k,alfred]'",
                "machine": f"{os.cpu_count()} cores", "wall_seconds": total,
                "second_repro_is_noop": second_is_noop, "embedding_store": store,
                "written_by": "measure/bench_two_benchmarks.py",
                # each benchmark's `dvc metrics show` row: the judge's agreement on val, the
                # Step 1-2 evidence
                "headlines": {b: json.loads((dest / f"data/{b}/metrics/headline.json")
                                            .read_text()) for b in ("actplan1k", "alfred")}}
        write_results(out / "table1.json", {**source, **table, "meta": meta})
        md = (dest / "data/report/table1.md").read_text()
        (out / "table1.md").write_text(
            md + f"\nMade by `{meta['written_by']}` at git revision {meta['git_revision']} "
            f"({meta['command']}, params hash {meta['params_hash']}, {total / 60:.1f} min wall "
            f"on {meta['machine']}, embedding store {store}; second `dvc repro` a no-op: "
            f"{second_is_noop}).\n")
        resources = stage_resources(dest / "data")
        write_results(out / "two_benchmarks_timing.json",
                      {"stages_seconds": stages, "stage_resources": resources, **meta})
        table_json = json.loads((out / "table1.json").read_text())
        table_json["meta"]["stage_resources"] = resources
        write_results(out / "table1.json", table_json)
        (out / "table1.md").write_text((out / "table1.md").read_text() + resources_md(resources))
        print(f"whole DAG {total / 60:.1f} min; second repro no-op: {second_is_noop}; "
              f"wrote {out}/table1.md")
        return 0 if second_is_noop else 1
    finally:
        if store_dir:
            shutil.rmtree(store_dir, ignore_errors=True)
        if not args.keep:
            shutil.rmtree(dest, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
