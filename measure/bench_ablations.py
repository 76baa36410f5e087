"""Table 2 on the real benchmarks, from a clean workspace, timed: `gala ablations run` in a scratch copy.

Copies the project's tracked files into a fresh git + DVC repo (``--dest``), points the
benchmarks at their data (``ACTPLAN1K_ROOT`` / ``ALFRED_ROOT``, else ``../shared/<name>``),
and runs the Table 2 rows (the paper's five and the control) x ``--seeds`` as DVC experiments, one at a time, with the
default params (the same ones `dvc repro` uses); then copies the report to
``results/table2_<benchmarks>.{md,json,png}`` with the git revision, the params hash and the
grid's wall time (2 cores here).

    python measure/bench_ablations.py --benchmark demo                 # generated households, val
    python measure/bench_ablations.py --benchmark actplan1k            # ActPlan-1K val
    python measure/bench_ablations.py --benchmark alfred --seeds 0     # ALFRED valid_seen

An interrupted run resumes: rerun with the same ``--dest`` (finished cells are kept).

The copy is of the working tree, so the script refuses a checkout whose tracked files differ
from HEAD (naming them; the pipeline's own outputs under ``data/``, ``dvc.lock``,
``params.yaml`` and ``results/`` aside): the results file's ``experiments_revision`` is then
the clean commit every experiment's code and ``conf/`` are, and a grid made at a dirty
revision is never written to ``results/``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]

from gala_core.provenance import DERIVED, require_clean, stamp, write_results  # noqa: E402
from gala_core.scratch import make_scratch_project, project_env  # noqa: E402


def data_root(name: str) -> Path:
    env = os.environ.get(f"{name.upper()}_ROOT")
    return Path(env) if env else (REPO_ROOT.parent / "shared" / name).resolve()


def main(argv: list[str] | None = None) -> int:
    import yaml

    from gala_core.evaluation.ablations import ROWS
    from gala_core.pipeline.report import params_hash

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--benchmark", action="append", required=True)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--rows", nargs="+", default=[r.key for r in ROWS])
    ap.add_argument("--dest", default="/tmp/gala-table2")
    ap.add_argument("--results", default=str(REPO_ROOT / "results"))
    ap.add_argument("-S", "--set", dest="overrides", action="append", default=[],
                    help="extra Hydra override for every experiment (e.g. a smaller run)")
    ap.add_argument("--report-only", action="store_true",
                    help="no run: the table from the scratch project's finished experiments, "
                         "with this checkout's code")
    args = ap.parse_args(argv)

    dest = Path(args.dest) / "project"
    from gala_core.params import compose

    # a benchmark the pipeline generates (demo-data) has no release to point at
    generated = compose(REPO_ROOT / "conf", [f"benchmark=[{','.join(args.benchmark)}]"])[
        "generated"]
    roots = {name: data_root(name) for name in args.benchmark if name not in generated}
    for name, root in roots.items():
        if not root.is_dir():
            print(f"{name}: no data at {root} (set {name.upper()}_ROOT)", file=sys.stderr)
            return 2
    # the revision the experiments' code comes from (the copy is not this repository), kept
    # inside the copy's .git so that the copy's own tree stays clean for the grid's check
    source = dest / ".git" / "gala_source_revision"
    if not (dest / ".git").is_dir():
        try:  # untracked files are not copied: only tracked changes would leak into the copy
            revision = require_clean(REPO_ROOT, "measure/bench_ablations.py",
                                     (*DERIVED, "results/"), untracked=False)
        except Exception as err:  # GalaError: the message names the files
            print(err, file=sys.stderr)
            return 2
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        env = make_scratch_project(dest, roots or None)
        source.write_text(revision + "\n")
    else:  # resume: same scratch project, same experiments
        env = project_env(dest)
    cmd = [sys.executable, "-m", "gala_core.cli", "ablations", "run", "--rows", *args.rows,
           "--seeds", *map(str, args.seeds), "--out", "data/report"]
    for override in args.overrides:
        cmd += ["-S", override]
    t0 = time.perf_counter()
    if not args.report_only:
        proc = subprocess.run(cmd, cwd=dest, env=env)
        if proc.returncode != 0:
            print(f"gala ablations run failed ({proc.returncode}); the scratch project is "
                  f"{dest}", file=sys.stderr)
            return proc.returncode
    wall = time.perf_counter() - t0
    # the table with this checkout's code (the same as the copy's unless --report-only)
    from gala_core.pipeline.ablations import report

    report(dest, dest / "data/report", split="val")

    params = yaml.safe_load((dest / "params.yaml").read_text())
    tag = "_".join(args.benchmark)
    out = Path(args.results)
    out.mkdir(parents=True, exist_ok=True)
    data = json.loads((dest / "data/report/table2.json").read_text())
    previous = out / f"table2_{tag}.json"
    experiments_revision = source.read_text().strip() if source.is_file() else "unknown"
    if experiments_revision == "unknown" or experiments_revision.endswith("+dirty"):
        print(f"{dest}: its experiments ran at {experiments_revision}, not at a clean commit; "
              f"not written to {out} (run the grid again from a clean checkout)",
              file=sys.stderr)
        return 2
    if args.report_only and previous.is_file():  # keep the run's own timing, if it is this grid's
        before = json.loads(previous.read_text())
        if before.get("experiments_revision") == experiments_revision:
            data["run_wall_s"] = before.get("run_wall_s") or before.get("wall_s_this_call")
    data.update({**stamp(), "params_hash": params_hash(params),
                 "experiments_revision": experiments_revision,
                 "params_hash_of": "params.yaml of the scratch project (conf/ at that revision "
                                   "with the benchmarks' roots)",
                 "wall_s_this_call": None if args.report_only else round(wall, 1),
                 **({} if args.report_only else {"run_wall_s": round(wall, 1)}),
                 "cpus": os.cpu_count(),
                 "overrides": args.overrides, "command": " ".join(["python",
                                                                    *sys.argv])})
    write_results(out / f"table2_{tag}.json", data)
    times = sorted(t for t in data["finished"].values() if t)
    md = (dest / "data/report/table2.md").read_text()
    (out / f"table2_{tag}.md").write_text(
        md + f"\nExperiments run with the code of {data['experiments_revision']}; table made by "
        f"`{data['command']}` at {data['git_revision']} (params hash "
        f"{data['params_hash']}) on {data['cpus']} CPUs"
        + (f"; the experiments finished between {times[0]} and {times[-1]}" if times else "")
        + (f"; the run took {data['run_wall_s']} s" if data.get("run_wall_s") else "")
        + ".\n")
    if (dest / "data/report/table2.png").is_file():
        shutil.copy2(dest / "data/report/table2.png", out / f"table2_{tag}.png")
    print(f"wrote {out}/table2_{tag}.{{md,json,png}} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
