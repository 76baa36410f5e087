"""Does a fresh clone reproduce the committed numbers? `dvc repro` in a clone, hashes compared.

Clones this checkout's HEAD (committed files only, as a new user gets them), runs the README's
main job (`dvc repro`, the default DAG on the generated households) with this interpreter, and
compares every output hash the run writes into the clone's `dvc.lock` with the committed
`dvc.lock`. The stages' resource records (`metrics/resources/*.json`: wall time, peak memory)
are run records, not results, and are listed apart. Writes a JSON report with the git revision
and the environment (`gala_core.provenance.stamp`):

    python measure/repro_check.py [--keep DIR] [--json results/repro_check.json]

Exit status 0 when every result hash matches, 1 otherwise. Promised: identical on the same
lock file and machine kind (docs/reproducibility.md).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from gala_core.provenance import stamp, write_results
from gala_core.scratch import project_env, run

REPO = Path(__file__).resolve().parents[1]
RUN_RECORDS = "/metrics/resources/"  # wall time and peak RSS: differ on every run


def out_hashes(lock_path: Path) -> dict[str, str]:
    """``stage -> out path -> md5`` of a dvc.lock, flattened to ``"stage:path" -> md5``."""
    lock = yaml.safe_load(lock_path.read_text())
    return {f"{stage}:{o['path']}": o.get("md5") for stage, body in lock["stages"].items()
            for o in body.get("outs", [])}


def compare(committed: dict[str, str], rerun: dict[str, str]) -> dict:
    results = sorted(k for k in committed.keys() | rerun.keys() if RUN_RECORDS not in k)
    differ = [k for k in results if committed.get(k) != rerun.get(k)]
    return {"outputs": len(results), "identical": len(results) - len(differ), "differ": differ,
            "run_records": sorted(k for k in rerun if RUN_RECORDS in k)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", default=None, help="clone here and keep it (default: a temp dir)")
    ap.add_argument("--json", default=None, help="write the report here")
    args = ap.parse_args(argv)
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="gala-repro-"))
    dest = base / "clone"
    try:
        subprocess.run(["git", "clone", "-q", str(REPO), str(dest)], check=True)
        # the clone's own commit and lock: this checkout may move on while the run lasts
        committed = base / "committed.dvc.lock"
        committed.write_text(subprocess.run(["git", "show", "HEAD:dvc.lock"], cwd=dest,
                                            check=True, capture_output=True, text=True).stdout)
        # cold, as on a machine that never ran the project: every vector computed here
        env = {**project_env(dest), "GALA_CACHE_DIR": "off"}
        stamped = stamp(dest)  # before the run rewrites the tracked resource records
        t0 = time.perf_counter()
        run([sys.executable, "-m", "dvc", "repro"], dest, env)
        wall = round(time.perf_counter() - t0, 1)
        report = {**stamped, "command": "dvc repro (fresh clone of HEAD)", "wall_s": wall,
                  **compare(out_hashes(committed), out_hashes(dest / "dvc.lock"))}
    finally:
        if not args.keep:
            shutil.rmtree(base, ignore_errors=True)
    print(f"[repro-check] {report['identical']} of {report['outputs']} outputs identical to the "
          f"committed dvc.lock ({len(report['run_records'])} resource records apart) in "
          f"{wall} s" + (f"; differ: {', '.join(report['differ'])}" if report["differ"] else ""))
    if args.json:
        # the report's stamp is the fresh clone's (taken before its run): write_results keeps it
        write_results(args.json, report)
    return 0 if not report["differ"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
