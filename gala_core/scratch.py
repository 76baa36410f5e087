"""A scratch copy of this checkout as a fresh git + DVC repo, for end-to-end tests and scripts.

``make_scratch_project(dest, roots={"actplan1k": path})`` copies the git-tracked files (no
``data/`` artifacts; no ``dvc.lock`` unless ``keep_lock``), sets each named benchmark's ``root``
in ``conf/benchmark/<name>.yaml`` as a user would (an absolute path outside the repo) and makes
those benchmarks the copy's default (``benchmark: [...]`` in ``conf/config.yaml``, so that
``dvc exp run``, which recomposes ``conf/``, keeps them), recomposes ``params.yaml`` (with Hydra
``overrides``, e.g. ``["demo_data.n=12"]``) and commits, and returns the environment to run
``python -m dvc`` with (this interpreter first on PATH, the copy on PYTHONPATH).

It copies the checkout this package is installed from (``pip install -e .``), so it is a
developer's tool: ``measure/`` scripts and the end-to-end tests use it, as does
``shared_data_root`` (where a benchmark's public copy lies beside the checkout).
``timed_dvc`` runs ``python -m dvc`` in a copy and times each stage from its output;
``stage_resources`` reads the stages' own resource records back.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """Run a command; on failure raise with its output (the message a failing test needs)."""
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def project_env(dest: Path) -> dict[str, str]:
    """The environment to run ``python -m dvc`` in the copy with: this interpreter first on
    PATH, the copy on PYTHONPATH, a git identity for DVC's experiment commits."""
    return {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",
            "PYTHONPATH": str(dest), "DVC_NO_ANALYTICS": "1", "GIT_AUTHOR_NAME": "t",
            "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}


def make_scratch_project(dest: Path, roots: dict[str, Path] | None = None,
                         overrides: tuple[str, ...] = (), keep_lock: bool = False,
                         default: bool = True) -> dict[str, str]:
    """``default``: make the benchmarks of ``roots`` the copy's default (else the repository's
    default stays, and a run names them: ``dvc exp run -S 'benchmark=[...]'``)."""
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
    if roots:
        import re

        for name, root in roots.items():
            conf = dest / "conf" / "benchmark" / f"{name}.yaml"
            conf.write_text(re.sub(r"(?m)^    root: .*$", f"    root: {root}",
                                   conf.read_text(), count=1))
        if default:
            root_conf = dest / "conf/config.yaml"
            root_conf.write_text(root_conf.read_text().replace(
                "  - benchmark: [demo]\n", f"  - benchmark: [{', '.join(roots)}]\n"))
    env = project_env(dest)
    run([sys.executable, "-m", "gala_core.params", *overrides], dest, env)
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):
        run(cmd, dest, env)
    return env


def shared_data_root(name: str, env_var: str) -> Path:
    """``$env_var`` or ``../shared/<name>`` beside the checkout: where tests and scripts find a
    benchmark's public copy (``ACTPLAN1K_ROOT``, ``ALFRED_ROOT``)."""
    return Path(os.environ.get(env_var, REPO.parent / "shared" / name))


def edit_yaml(path: Path, update) -> None:
    """Load ``path``, let ``update`` change the dict in place, write it back."""
    import yaml

    cfg = yaml.safe_load(path.read_text())
    update(cfg)
    path.write_text(yaml.safe_dump(cfg, sort_keys=False, allow_unicode=True))


def timed_dvc(args: list[str], cwd: Path, env: dict[str, str]) -> tuple[dict[str, float], float]:
    """Run ``python -m dvc ARGS``; (wall seconds per stage, total), from its output."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "dvc", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    stages: dict[str, float] = {}
    current, started = None, t0
    assert proc.stdout is not None
    for line in proc.stdout:
        sys.stdout.write(line)
        if line.startswith("Running stage '"):
            now = time.perf_counter()
            if current:
                stages[current] = round(now - started, 1)
            current, started = line.split("'")[1], now
    proc.wait()
    total = time.perf_counter() - t0
    if current:
        stages[current] = round(time.perf_counter() - started, 1)
    if proc.returncode != 0:
        raise SystemExit(f"dvc {' '.join(args)} failed ({proc.returncode})")
    return stages, round(total, 1)


def stage_resources(data: Path) -> dict[str, dict]:
    """``stage@benchmark`` -> its resource record (wall_s, cpu_s, peak_rss_mb) as the stage
    wrote it under ``data/<benchmark>/metrics/resources/``."""
    out = {}
    for path in sorted(data.glob("*/metrics/resources/*.json")):
        record = json.loads(path.read_text())
        out[f"{path.stem}@{path.parents[2].name}"] = {
            k: record[k] for k in ("wall_s", "cpu_s", "peak_rss_mb") if k in record}
    return out
