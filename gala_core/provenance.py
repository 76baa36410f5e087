"""What a results file records about the run that made it: the code, the environment.

``git_revision()`` names the commit (``+dirty`` with uncommitted changes to tracked files), and
``environment()`` the interpreter, the machine kind and the exact versions of the packages that
decide the figures, with the sha256 of the lock file they were installed from
(``requirements.lock``). A figure is promised identical only on the same revision, lock and
machine kind (``docs/reproducibility.md``).
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LOCK_FILE = "requirements.lock"
# the packages whose version can move a figure (numerics, models, data I/O, the DAG runner)
PACKAGES = ("torch", "torch-geometric", "transformers", "sentence-transformers", "numpy",
            "scikit-learn", "polars", "pyarrow", "dvc", "hydra-core", "accelerate", "peft")


def git_revision(repo: str | Path = REPO) -> str:
    """HEAD of ``repo``, ``+dirty`` with uncommitted changes to tracked files; ``unknown``
    outside a git checkout."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=repo, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev + ("+dirty" if dirty else "")


# what a pipeline workspace writes itself: its artifacts, their lock, params.yaml recomposed
# from conf/ (the command's overrides are recorded with the results), and DVC's own state
DERIVED = ("data/", "dvc.lock", "params.yaml", ".dvc/")


def dirty_files(repo: str | Path = REPO, ignore: tuple[str, ...] = DERIVED,
                untracked: bool = True) -> list[str]:
    """Paths of ``repo`` that differ from HEAD: modified, staged, deleted and (``untracked``)
    untracked, not ignored files, less those under an ``ignore`` prefix."""
    proc = subprocess.run(["git", "status", "--porcelain=v1", "-z",
                           f"--untracked-files={'all' if untracked else 'no'}"],
                          cwd=repo, capture_output=True, text=True)
    if proc.returncode != 0:
        from gala_core.errors import GalaError

        raise GalaError(f"not a git checkout: {proc.stderr.strip()}", path=repo)
    entries = [e for e in proc.stdout.split("\0") if e]
    paths, skip = [], False
    for entry in entries:
        if skip:  # the source path of a rename
            skip = False
            continue
        status, path = entry[:2], entry[3:]
        skip = "R" in status or "C" in status
        if not path.startswith(ignore):
            paths.append(path)
    return sorted(paths)


def require_clean(repo: str | Path = REPO, what: str = "this run",
                  ignore: tuple[str, ...] = DERIVED, untracked: bool = True) -> str:
    """HEAD of ``repo`` when its tree is clean (:func:`dirty_files`), for a results file to name.

    Raises:
        GalaError: naming the dirty files, when there are any.
    """
    from gala_core.errors import GalaError

    dirty = dirty_files(repo, ignore, untracked)
    if dirty:
        shown = ", ".join(dirty[:20]) + (f" and {len(dirty) - 20} more" if len(dirty) > 20 else "")
        raise GalaError(f"{what} needs a clean tree, so that its results name the commit they "
                        f"ran at; commit or stash these first: {shown}", path=repo)
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True,
                          text=True, check=True).stdout.strip()


def lock_sha256(repo: str | Path = REPO) -> str | None:
    """sha256 (16 hex) of ``requirements.lock``; None where the checkout has none."""
    path = Path(repo) / LOCK_FILE
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else None


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str | None]:
    """name -> installed version (None: not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def environment(repo: str | Path = REPO) -> dict:
    """The run's environment: python, machine kind, lock hash, package versions."""
    import os

    return {"python": platform.python_version(), "machine": platform.machine(),
            "system": platform.system(), "cpus": os.cpu_count(),
            "lock_sha256_16": lock_sha256(repo), "packages": package_versions()}


def stamp(repo: str | Path = REPO) -> dict:
    """``{"git_revision": ..., "environment": ...}``: what every results file starts with."""
    return {"git_revision": git_revision(repo), "environment": environment(repo)}


def write_results(path: str | Path, report: dict) -> None:
    """``report`` as a results file at ``path``: the :func:`stamp` first, keys sorted."""
    import json

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({**stamp(), **report}, indent=2, sort_keys=True) + "\n")
