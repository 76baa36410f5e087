"""Do the stages write the same bytes under another CPU kernel family? One machine stands in for
another CPU: the DAG is reproduced once per forced kernel family and the hashes compared.

A machine with AVX-512 and one without run different vector kernels (torch's ATen kernels, MKL
inside torch, numpy's OpenBLAS), which sum floats in other orders. Forcing each family on one
machine (:data:`FAMILIES`: ``ATEN_CPU_CAPABILITY``, ``MKL_ENABLE_INSTRUCTIONS``,
``OPENBLAS_CORETYPE``) shows which stages' outputs depend on it. For each family this makes a
scratch project of the checkout (``gala_core.scratch``), runs ``dvc repro`` (all stages, or
``--targets``) and reads the output hashes from its ``dvc.lock``; then per stage: do the hashes
agree across families, and for a Parquet output that differs, which columns differ, in how
many rows, by how much (max abs diff of float values), and whether a non-float value (a label,
a plan, a decision) moved. Resource records (wall time, RSS) are run records and left out.

    python measure/repro_kernels.py [--kernels avx2,default] [--sizes test|default]
        [--targets STAGE ...] [--keep DIR] [--json results/repro_kernels.json]

Exit status 0 when every compared output agrees across the families, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

from gala_core.provenance import stamp, write_results
from gala_core.scratch import make_scratch_project, run

REPO = Path(__file__).resolve().parents[1]

# what a CPU of each family runs: ATen's kernels, MKL's (torch's BLAS), OpenBLAS's (numpy's)
FAMILIES = {
    "avx512": {"ATEN_CPU_CAPABILITY": "avx512", "MKL_ENABLE_INSTRUCTIONS": "AVX512",
               "OPENBLAS_CORETYPE": "SkylakeX"},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
             "OPENBLAS_CORETYPE": "Haswell"},
    "default": {"ATEN_CPU_CAPABILITY": "default", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
                "OPENBLAS_CORETYPE": "Nehalem"},
}
# the test suite's sizes (tests/support/scratch.py): the whole DAG in minutes
TEST_SIZES = ("demo_data.n=24", "render.max_samples=2", "benchmarks.demo.tricl.epochs=2",
              "tricl.hidden_dim=32", "tricl.proj_dim=32", "tricl.probe.C=[0.1]",
              "tricl.probe.folds=2", "tricl.probe.max_iter=100", "finetune.epochs=1",
              "finetune.save_every_steps=0", "finetune.tiny.d_model=32", "finetune.tiny.heads=2",
              "finetune.tiny.encoder_layers=1", "finetune.tiny.decoder_layers=1",
              "finetune.tiny.text_encoder=hashed", "planner.num_candidates=2",
              "planner.max_new_tokens=128")
RUN_RECORDS = "/metrics/resources/"


def lock_outs(lock_path: Path) -> dict[str, dict[str, str]]:
    """stage -> out path -> md5 of a dvc.lock (run records left out)."""
    import yaml

    lock = yaml.safe_load(lock_path.read_text())
    return {stage: {o["path"]: o.get("md5") for o in body.get("outs", [])
                    if RUN_RECORDS not in o["path"]}
            for stage, body in lock["stages"].items()}


def _floats(v) -> list[float] | None:
    """The float values of a cell (a float, a list of floats, a list of lists); None when it
    holds anything else."""
    if isinstance(v, float):
        return [v]
    if isinstance(v, list) and all(isinstance(x, (float, list)) or x is None for x in v):
        out = []
        for x in v:
            sub = [x] if isinstance(x, float) or x is None else _floats(x)
            if sub is None:
                return None
            out.extend(sub)
        return out
    return None


def diff_column(a: list, b: list) -> dict:
    """Rows that differ, and for float cells the max abs difference; ``moved`` counts
    differing cells that are not floats (a label, a plan, a flag) or whose float shape or
    nullness changed."""
    rows = moved = 0
    max_abs = 0.0
    for x, y in zip(a, b):
        if x == y:
            continue
        rows += 1
        fx, fy = _floats(x), _floats(y)
        if fx is None or fy is None or len(fx) != len(fy) or \
                any((p is None) != (q is None) for p, q in zip(fx, fy)):
            moved += 1
            continue
        max_abs = max([max_abs] + [abs(p - q) for p, q in zip(fx, fy)
                                   if p is not None and not (math.isnan(p) and math.isnan(q))])
    return {"rows": rows, "max_abs_diff": float(f"{max_abs:.3g}"), "moved": moved}


def diff_parquet(a: Path, b: Path) -> dict:
    """Column -> :func:`diff_column` for the columns that differ (rows aligned by position)."""
    import pyarrow.parquet as pq

    ta, tb = pq.read_table(a), pq.read_table(b)
    if ta.schema.names != tb.schema.names or ta.num_rows != tb.num_rows:
        return {"shape": f"{ta.num_rows}x{ta.schema.names} vs {tb.num_rows}x{tb.schema.names}"}
    out = {}
    for name in ta.schema.names:
        ca, cb = ta.column(name).to_pylist(), tb.column(name).to_pylist()
        if ca != cb:
            out[name] = diff_column(ca, cb)
    return {"rows": ta.num_rows, "columns": out}


def _files(project: Path, out: str) -> dict[str, Path]:
    path = project / out
    if path.is_file():
        return {out: path}
    return {str(p.relative_to(project)): p for p in sorted(path.rglob("*")) if p.is_file()}


def compare(projects: dict[str, Path], outs: dict[str, dict[str, dict[str, str]]]) -> dict:
    """stage -> {agree, differ: {file: column diffs or 'bytes'}} across the families."""
    first, *rest = list(projects)
    report = {}
    for stage in sorted(outs[first]):
        hashes = {k: outs[k].get(stage) for k in projects}
        agree = all(hashes[k] == hashes[first] for k in rest)
        entry: dict = {"agree": agree}
        if not agree:
            differ = {}
            for out in outs[first][stage]:
                for rel, fa in _files(projects[first], out).items():
                    for k in rest:
                        fb = projects[k] / rel
                        if fb.is_file() and fa.read_bytes() == fb.read_bytes():
                            continue
                        differ[rel] = (diff_parquet(fa, fb) if rel.endswith(".parquet")
                                       and fb.is_file() else "bytes differ")
            entry["differ"] = differ
        report[stage] = entry
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kernels", default="avx2,default",
                    help=f"comma-separated kernel families, of {list(FAMILIES)}")
    ap.add_argument("--sizes", choices=("test", "default"), default="test",
                    help="test: the suite's sizes (minutes); default: the committed demo DAG")
    ap.add_argument("--targets", nargs="*", default=[], help="stages to reproduce (default all)")
    ap.add_argument("--keep", default=None, help="make the projects here and keep them")
    ap.add_argument("--json", default=None, help="write the report here")
    args = ap.parse_args(argv)
    families = args.kernels.split(",")
    unknown = [k for k in families if k not in FAMILIES]
    if unknown or len(families) < 2:
        ap.error(f"--kernels: at least two of {list(FAMILIES)}, got {args.kernels!r}")
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="gala-kernels-"))
    overrides = TEST_SIZES if args.sizes == "test" else ()
    projects, outs, wall, capability = {}, {}, {}, {}
    try:
        for k in families:
            dest = base / k
            env = {**make_scratch_project(dest, overrides=overrides), **FAMILIES[k],
                   # each family computes every vector itself: a shared store would hand
                   # the second family the first one's embeddings
                   "GALA_CACHE_DIR": "off"}
            # what the stages' torch runs under this environment (the CPU may lack a family)
            capability[k] = run([sys.executable, "-c", "import torch; print(torch.backends."
                                 "cpu.get_cpu_capability())"], dest, env).stdout.strip()
            t0 = time.perf_counter()
            run([sys.executable, "-m", "dvc", "repro", *args.targets], dest, env)
            wall[k] = round(time.perf_counter() - t0, 1)
            projects[k], outs[k] = dest, lock_outs(dest / "dvc.lock")
            print(f"[repro-kernels] {k}: dvc repro in {wall[k]} s", flush=True)
        stages = compare(projects, outs)
    finally:
        if not args.keep:
            shutil.rmtree(base, ignore_errors=True)
    agree = sorted(s for s, e in stages.items() if e["agree"])
    differ = sorted(s for s, e in stages.items() if not e["agree"])
    report = {"command": "dvc repro per kernel family (scratch copies of the checkout)",
              "kernels": {k: FAMILIES[k] for k in families}, "torch_capability": capability,
              "sizes": args.sizes,
              "overrides": list(overrides), "targets": args.targets, "wall_s": wall,
              "stages": stages, "agree": agree, "differ": differ}
    print(f"[repro-kernels] {len(agree)} of {len(stages)} stages agree across {families}"
          + (f"; differ: {', '.join(differ)}" if differ else ""))
    if args.json:
        write_results(args.json, report)
    else:
        print(stamp()["environment"]["cpu"])
    return 0 if not differ else 1


if __name__ == "__main__":
    raise SystemExit(main())
