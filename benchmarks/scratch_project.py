"""A scratch copy of this project as a fresh git + DVC repo, for end-to-end tests and benchmarks.

``make_scratch_project(dest, dataset_root)`` copies the git-tracked files (no ``data/``
artifacts; no ``dvc.lock`` unless ``keep_lock``), sets ``dataset.root`` (and the judge's
labelled ActPlan-1K root) in ``conf/`` as a user would (an absolute path outside the repo),
recomposes ``params.yaml`` (with Hydra ``overrides``, e.g.
``["dataset=demo", "demo_data.n=12"]``) and commits, and returns the environment to run
``python -m dvc`` with (this interpreter first on PATH, the copy on PYTHONPATH).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """Run a command; on failure raise with its output (the message a failing test needs)."""
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def make_scratch_project(dest: Path, dataset_root: Path | None = None,
                         overrides: tuple[str, ...] = (), keep_lock: bool = False
                         ) -> dict[str, str]:
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        # data/: a clone has the tracked metrics too, which the committed lock records
        if (REPO / rel).is_file() and (keep_lock or not rel.startswith("data/")):
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, dest / rel)
    (dest / "data").mkdir(exist_ok=True)
    if not keep_lock:  # keep_lock: as a fresh clone has it (committed stages up to date)
        (dest / "dvc.lock").unlink(missing_ok=True)
    if dataset_root is not None:
        for name in ("conf/dataset/actplan1k.yaml", "conf/evaluate/default.yaml"):
            conf = dest / name  # the dataset and the judge's labelled copy
            conf.write_text(conf.read_text().replace("root: ../shared/actplan1k",
                                                     f"root: {dataset_root}"))
        # an ActPlan-1K root given: that is the copy's default dataset, also for `dvc exp run`
        # (which recomposes conf/), whatever the repository's default is
        root_conf = dest / "conf/config.yaml"
        root_conf.write_text(root_conf.read_text().replace("  - dataset: demo\n",
                                                           "  - dataset: actplan1k\n"))
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",
           "PYTHONPATH": str(dest), "DVC_NO_ANALYTICS": "1", "GIT_AUTHOR_NAME": "t",
           "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    run([sys.executable, "-m", "gala_core.params", *overrides], dest, env)
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):
        run(cmd, dest, env)
    return env
