"""ALFRED alone through the real DAG, timed: ``dvc repro evaluate@alfred`` in a fresh copy.

Makes a scratch copy of this clean checkout (a fresh git + DVC repo, nothing cached, ALFRED the
only benchmark, its root ``--alfred``), runs ``dvc repro evaluate@alfred`` in it, checks that a
second ``dvc repro`` is a no-op, and writes ``results/alfred_dag.json``: every stage's own
resource record (wall and CPU seconds, peak RSS, copied unchanged from
``data/alfred/metrics/resources/``), the val metrics of ``data/alfred/eval/planner.json``,
ALFRED's finetune settings, the revision and the params hash.

The caches are part of what a timing means, so the file says which were warm:

- ``--store cold`` (default): an empty ``GALA_CACHE_DIR`` (a fresh machine: every sentence
  embedding, token state and featurised example computed);
- ``--store warm``: this user's text-embedding store, with an empty planner feature cache
  (``tiny-features/``), so finetune featurises as on its first run.

    python measure/bench_alfred_repro.py                  # ~8-10 min on 2 idle cores
    python measure/bench_alfred_repro.py --store warm --keep /tmp/gala-alfred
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

from gala_core.embeddings import cache_root
from gala_core.provenance import require_clean, stamp, write_results
from gala_core.scratch import make_scratch_project, stage_resources, timed_dvc

REPO = Path(__file__).resolve().parents[1]


def store_for_run(kind: str, tmp: Path) -> Path:
    """The ``GALA_CACHE_DIR`` of the run: empty (cold), or this user's vector stores without
    the planner's feature cache (warm), as a folder under ``tmp``."""
    store = tmp / "store"
    store.mkdir()
    user = cache_root()
    if kind == "warm" and user is not None and user.is_dir():
        for entry in user.iterdir():  # the vector stores; tiny-features/ left out
            if entry.name != "tiny-features":
                (store / entry.name).symlink_to(entry.resolve())
    return store


def main(argv: list[str] | None = None) -> int:
    import yaml

    from gala_core.pipeline.report import params_hash

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alfred", default=str(REPO.parent / "shared" / "alfred"))
    ap.add_argument("--store", choices=("cold", "warm"), default="cold")
    ap.add_argument("--keep", default=None, help="folder for the scratch repo (kept)")
    ap.add_argument("--out", default=str(REPO / "results" / "alfred_dag.json"))
    args = ap.parse_args(argv)
    alfred = Path(args.alfred).resolve()
    if not alfred.is_dir():
        print(f"alfred: no data at {alfred} (pass --alfred)", file=sys.stderr)
        return 2
    try:  # the results file names the clean commit the copy is
        revision = require_clean(REPO, "measure/bench_alfred_repro.py", untracked=False)
    except Exception as err:  # GalaError: the message names the files
        print(err, file=sys.stderr)
        return 2
    source = stamp()
    tmp = Path(tempfile.mkdtemp(prefix="gala-alfred-"))
    dest = Path(args.keep) if args.keep else tmp / "project"
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir(parents=True)
    try:
        env = {**make_scratch_project(dest, {"alfred": alfred}),
               "HF_HUB_OFFLINE": "1", "YOLO_OFFLINE": "true",
               "GALA_CACHE_DIR": str(store_for_run(args.store, tmp))}
        stages, total = timed_dvc(["repro", "evaluate@alfred"], dest, env)
        noop = subprocess.run([sys.executable, "-m", "dvc", "repro", "evaluate@alfred"],
                              cwd=dest, env=env, capture_output=True, text=True)
        params = yaml.safe_load((dest / "params.yaml").read_text())
        records = {name.split("@")[0]: record
                   for name, record in stage_resources(dest / "data").items()}
        val = json.loads((dest / "data/alfred/eval/planner.json").read_text())
        write_results(Path(args.out), {
            **source, "experiments_revision": revision, "params_hash": params_hash(params),
            "what": f"`dvc repro evaluate@alfred` in a fresh copy of the clean checkout (ALFRED "
                    f"the only benchmark, an empty DVC cache, embedding store {args.store}; "
                    f"the planner's feature cache empty), on {os.cpu_count()} CPUs; stage "
                    "records and val metrics copied unchanged from the run's "
                    "data/alfred/metrics/resources/*.json and data/alfred/eval/planner.json",
            "embedding_store": args.store, "cpus": os.cpu_count(),
            "finetune_alfred": params["benchmarks"]["alfred"]["finetune"],
            "stages": records, "stages_seconds_dvc": stages, "wall_s": total,
            "second_repro_is_noop": noop.returncode == 0 and "Running stage" not in noop.stdout,
            "val": val, "written_by": "measure/bench_alfred_repro.py"})
        print(f"finetune@alfred {records.get('finetune', {}).get('wall_s')} s; whole DAG "
              f"{total:.0f} s; wrote {args.out}")
        return 0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
