"""What a results file records about the run that made it: the code, the environment.

``git_revision()`` names the commit (``+dirty`` with uncommitted changes to tracked files), and
``environment()`` the interpreter, the machine kind and the exact versions of the packages that
decide the figures, with the sha256 of the lock file they were installed from
(``requirements.lock``), and ``cpu()`` the CPU model and the kernels the numerics ran on (torch's
vector capability, the BLAS / OpenMP libraries threadpoolctl finds, the environment variables
that force a kernel family). The kernel family decides the last bits of float sums, so a figure
is promised identical only on the same revision, lock and kernels (``docs/reproducibility.md``).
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
# environment variables that force a kernel family or a thread count (recorded when set)
KERNEL_ENV = ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "MKL_CBWR", "OPENBLAS_CORETYPE",
              "NPY_DISABLE_CPU_FEATURES", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
              "OPENBLAS_NUM_THREADS")
# the /proc/cpuinfo flags that decide which vector kernels run
VECTOR_FLAGS = ("sse4_2", "avx", "fma", "avx2", "avx512f", "avx512bw", "avx512_vnni",
                "avx512_bf16", "amx_tile")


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


def cpuinfo(path: str | Path = "/proc/cpuinfo") -> tuple[str | None, list[str]]:
    """(model name, flags) of the first processor in ``path``; (None, []) where it is absent
    (not Linux)."""
    model, flags = None, []
    try:
        text = Path(path).read_text()
    except OSError:
        return model, flags
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model is None:
            model = value.strip()
        elif key == "flags" and not flags:
            flags = value.split()
    return model, flags


def kernels() -> dict:
    """The kernels the numerics run on: torch's CPU capability (``ATEN_CPU_CAPABILITY`` or the
    best the CPU has) and BLAS (linked into torch, so threadpoolctl cannot see it), and each
    BLAS / OpenMP library loaded (numpy's OpenBLAS, OpenMP), as threadpoolctl reports it."""
    import re

    import torch  # loads its OpenMP, so that threadpoolctl sees it
    from threadpoolctl import threadpool_info

    blas = re.search(r"BLAS_INFO=(\w+)", torch.__config__.show())

    libs = [{k: lib.get(k) for k in ("user_api", "internal_api", "architecture", "num_threads",
                                     "version", "prefix")} for lib in threadpool_info()]
    return {"torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "torch_blas": blas.group(1) if blas else None,
            "torch_mkldnn": torch.backends.mkldnn.is_available(),
            "torch_num_threads": torch.get_num_threads(),
            "threadpools": sorted(libs, key=lambda lib: (lib["user_api"] or "",
                                                         lib["prefix"] or ""))}


def cpu() -> dict:
    """CPU model, its vector flags, the kernels in use and the kernel-forcing variables set."""
    import os

    model, flags = cpuinfo()
    return {"model": model or platform.processor() or None,
            "vector_flags": [f for f in VECTOR_FLAGS if f in flags],
            **kernels(), "kernel_env": {k: os.environ[k] for k in KERNEL_ENV if k in os.environ}}


def environment(repo: str | Path = REPO) -> dict:
    """The run's environment: python, machine kind, CPU and kernels, lock hash, package
    versions."""
    import os

    return {"python": platform.python_version(), "machine": platform.machine(),
            "system": platform.system(), "cpus": os.cpu_count(), "cpu": cpu(),
            "lock_sha256_16": lock_sha256(repo), "packages": package_versions()}


def stamp(repo: str | Path = REPO) -> dict:
    """``{"git_revision": ..., "environment": ...}``: what every results file starts with."""
    return {"git_revision": git_revision(repo), "environment": environment(repo)}


def write_results(path: str | Path, report: dict) -> None:
    """``report`` as a results file at ``path``: the :func:`stamp` first, keys sorted. A
    report that carries its own ``git_revision`` / ``environment`` (stamped before a long run,
    or of another checkout) keeps them."""
    dump_results(path, {**stamp(), **report})


def dump_results(path: str | Path, data: dict) -> None:
    """``data`` serialised as every results file is (JSON, keys sorted, indent 2, a final
    newline), unstamped: :func:`write_results` stamps, this alone re-serialises a file that
    holds its provenance already (``python -m gala_core.provenance --reformat FILE ...``)."""
    import json

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def main(argv: list[str] | None = None) -> int:
    """``--reformat FILE ...``: rewrite results files through :func:`dump_results`, their
    content (provenance included) unchanged."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--reformat", nargs="+", required=True, metavar="FILE")
    args = ap.parse_args(argv)
    for name in args.reformat:
        path = Path(name)
        data = json.loads(path.read_text())
        if not isinstance(data, dict):
            raise SystemExit(f"{path}: a results file holds a JSON object, not "
                             f"{type(data).__name__}")
        dump_results(path, data)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
