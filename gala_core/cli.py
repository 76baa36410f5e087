"""``gala``: inspect artifacts, evaluate plans, run a stage outside DVC.

Errors caused by input (a missing file, a bad parameter) print one line naming the file and
the problem and exit with status 2; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from gala_core.config import section
from gala_core.errors import GalaError, run_guarded  # noqa: F401 (re-exported)


def inspect_artifact(path: str, rows: int = 5) -> None:
    """Print an artifact's schema (with column docs), row count and first rows."""
    import polars as pl

    from gala_core.data import schema
    from gala_core.data.io import read_table

    table = read_table(path)
    known = next((name for name, s in schema.ARTIFACTS.items()
                  if s.names == table.schema.names), None)
    print(f"{path}: {table.num_rows} rows, {table.num_columns} columns"
          + (f" ({known} artifact)" if known else ""))
    print(schema.describe(schema.ARTIFACTS[known] if known else table.schema))
    with pl.Config(tbl_cols=-1, fmt_str_lengths=40, tbl_width_chars=160):
        print(pl.from_arrow(table).head(rows))


def evaluate_command(dataset: str, plans: str, out: str, params_path: str,
                     dataset_name: str = "auto", agreement: bool = False) -> None:
    """Score one plan source on dataset roots; write metrics.json, samples.parquet, table1.md.

    Each root is read by the adapter its layout calls for. Corr comes from the judge of
    ``evaluate.judge`` (default: the fitted judge shipped with the package), so a root holding
    only unseen activities, without a train split or a DVC cache, is scored the same way as
    the pipeline scores its own data.
    """
    import time
    from pathlib import Path

    from gala_core.benchmarks.registry import detect_dataset, load_dataset
    from gala_core.data import schema
    from gala_core.data.io import write_json, write_table, write_text
    from gala_core.data.sources import LABELS
    from gala_core.evaluation import metrics as ev
    from gala_core.evaluation import reports as rep
    from gala_core.evaluation.table1 import benchmark_part, joint_table
    from gala_core.pipeline.evaluate import benchmark_scoring

    params = _params_or_conf(params_path)
    cfg = section(params, "evaluate")
    t0 = time.perf_counter()
    roots = [dataset] if isinstance(dataset, str) else list(dataset)
    by_benchmark: dict[str, list[dict]] = {}
    notes: list[str] = []
    for root in roots:  # each root read by the benchmark its layout calls for
        name = detect_dataset(root) if dataset_name == "auto" else dataset_name
        found, found_notes = load_dataset(name, root,
                                          _benchmark_params(params, name)["dataset"]["prepare"],
                                          progress=False)
        by_benchmark.setdefault(name, []).extend(found)
        notes.extend(found_notes)
    sources = [plans] + ([s for s in LABELS if s != plans] if agreement else [])
    rows: dict[str, list[dict]] = {src: [] for src in sources}
    per: dict[str, dict] = {}
    parts, lines = [], []
    for name, group in sorted(by_benchmark.items()):  # one block per benchmark, never pooled
        bench, executor, bench_cfg = benchmark_scoring(_benchmark_params(params, name), cfg)
        group_rows, group_metrics, group_lines = ev.run_sources(group, sources, bench_cfg,
                                                                executor=executor)
        for src in sources:
            rows[src].extend(group_rows[src])
        per[name] = group_metrics[plans]
        parts.append(benchmark_part(bench.name, bench.title, bench.corr, bench.variants,
                                    {ev.source_key(plans): group_metrics[plans]}, {}, "tiny"))
        lines.extend(group_lines)
    samples = [s for group in by_benchmark.values() for s in group]
    write_table(rows[plans], Path(out) / "samples.parquet", schema.EVAL_SAMPLES)
    # one metrics block per benchmark, never pooled (the block itself when there is one)
    write_json(per if len(per) > 1 else next(iter(per.values())), Path(out) / "metrics.json")
    write_text(joint_table(parts, splits=("val", "test", "train"), with_paper=False)[0],
               Path(out) / "table1.md")
    if agreement:
        report = rep.write_agreement(out, samples, rows, cfg["agreement_fit_split"])
        lines.append(rep.agreement_summary(report))
    for line in notes + lines:
        print(f"[evaluate] {line}")
    print(f"[evaluate] wrote {out}/metrics.json, samples.parquet, table1.md"
          + (", agreement.json" if agreement else "") + f" ({time.perf_counter() - t0:.1f}s)")


def _params_or_conf(params_path: str) -> dict:
    """``params_path`` read, or where it does not exist (outside a DVC checkout's root) the
    composition of the package's ``conf/``: the defaults have one home, never restated here."""
    from pathlib import Path

    from gala_core.config import load_params
    from gala_core.errors import ConfigError
    from gala_core.params import REPO_CONF, compose

    if Path(params_path).exists():
        return load_params(params_path)
    if not REPO_CONF.is_dir():
        raise ConfigError(f"params file not found, and no conf/ at {REPO_CONF} to compose the "
                          "defaults from; pass --params", path=params_path)
    return compose(REPO_CONF)


def _benchmark_params(params: dict, name: str) -> dict:
    """The params a stage of benchmark ``name`` sees (``dataset`` = its section): from
    ``params`` where it enables the benchmark, else from ``conf/`` with the benchmark enabled
    (its own settings) and ``params``' evaluate section."""
    from gala_core.config import select_benchmark
    from gala_core.params import benchmark_params

    if name in (params.get("benchmarks") or {}):
        return select_benchmark(params, name)
    return {**benchmark_params(name), "evaluate": section(params, "evaluate")}


def demo_data_command(out: str, n: int, seed: int, params_path: str,
                      frames: bool = True) -> None:
    """Write ``n`` generated instances (ActPlan-1K layout) under ``out``, their gold plans
    checked under the simulator reading of ``params_path``'s ``evaluate`` section."""
    import time

    from gala_core.benchmarks.demo.generate import generate
    from gala_core.evaluation.simulator import sim_config_from

    t0 = time.perf_counter()
    evaluation = sim_config_from(section(_params_or_conf(params_path), "evaluate"))
    manifest = generate(out, n, seed, evaluation=evaluation, frames=frames)
    split = ", ".join(f"{k} {v}" for k, v in manifest["instances_per_split"].items())
    print(f"[demo-data] wrote {n} instances ({split}) in {manifest['households']} households to "
          f"{out} ({time.perf_counter() - t0:.1f}s); read them with "
          f"dataset.name=demo dataset.root={out}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gala", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("inspect", help="print an artifact's schema, row count and head")
    p.add_argument("path")
    p.add_argument("-n", "--rows", type=int, default=5)
    p = sub.add_parser("evaluate", help="score plans: Exec, LCS, Corr (the judge), Goal "
                                         "(normal / counterfactual)")
    p.add_argument("--dataset", required=True, action="append",
                   help="ActPlan-1K root (either public layout) or ALFRED json_2.1.0 tree, "
                        "recognised by its layout; repeat for a Table 1 with both")
    p.add_argument("--plans", required=True,
                   help="gold | gold_2 | gpt4v | gemini | gold_2_vs_1 | gold_1_vs_2 (a gold "
                        "style against the other style's reference) | a .parquet/.jsonl of "
                        "sample_id, plan")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--params", default="params.yaml",
                   help="params file whose 'evaluate' section is used (default: params.yaml; "
                        "conf/'s composition when it does not exist); a benchmark it does not "
                        "enable takes its settings from conf/")
    p.add_argument("--agreement", action="store_true",
                   help="also score the shipped GPT-4V and Gemini plans and report agreement "
                        "of Corr, Goal and LCS >= t with the human labels")
    p = sub.add_parser("demo-data", help="generate households in the ActPlan-1K layout "
                                         "(gold plans checked by the simulator)")
    p.add_argument("--n", type=int, default=40, help="instances (default 40)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--out", required=True, help="output folder (replaced)")
    p.add_argument("--no-frames", action="store_true", help="skip the floor-plan PNGs")
    p.add_argument("--params", default="params.yaml",
                   help="params file whose evaluate.simulator reading the gold plans must pass "
                        "(default: params.yaml)")
    _add_ablations(sub)
    return parser


def _add_ablations(sub) -> None:
    from gala_core.evaluation.ablations import ROWS
    from gala_core.pipeline.ablations import DEFAULT_PREFIX

    p = sub.add_parser("ablations", help="Table 2: the paper's ablation rows x seeds as DVC "
                                          "experiments, and their table")
    p.add_argument("action", choices=("run", "queue", "report"),
                   help="run: queue the grid, run it, write the table; queue: only queue it "
                        "(run later with `dvc exp run --run-all`); report: the table from the "
                        "finished experiments")
    p.add_argument("--rows", nargs="+", default=None, choices=[r.key for r in ROWS],
                   help="rows (default: all seven, the paper's five, the control and GaLa "
                        "(joint); the joint row only where the planner is the tiny one)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2],
                   help="seeds of tricl, finetune and planner (default: 0 1 2)")
    p.add_argument("--benchmark", action="append", default=None,
                   help="benchmarks to run on (repeat; default: params.yaml's, i.e. conf/)")
    p.add_argument("-S", "--set", dest="overrides", action="append", default=[],
                   help="extra Hydra override for every experiment (repeat)")
    p.add_argument("--prefix", default=DEFAULT_PREFIX,
                   help=f"experiment name prefix (default: {DEFAULT_PREFIX})")
    p.add_argument("--split", default="val", help="split the table reports (default: val)")
    p.add_argument("--out", default="data/report", help="folder of table2.* (default: "
                                                        "data/report)")
    p.add_argument("--n-boot", type=int, default=10_000, help="bootstrap resamples "
                                                              "(default: 10000)")
    p.add_argument("--jobs", type=int, default=1, help="experiments at a time (default: 1)")


def grid_rows(rows: list[str] | None, extra: Sequence[str]) -> list[str]:
    """The Table 2 rows to run: ``rows``, or all of them; joint training exists for the tiny
    planner only (``finetune.joint``), so the default leaves the joint row out of a grid on
    another backend, and naming it there is an error."""
    from gala_core.evaluation.ablations import ROWS
    from gala_core.params import compose

    backend = compose("conf", list(extra))["finetune"]["backend"]
    if backend == "tiny":
        return rows or [r.key for r in ROWS]
    if rows and "joint" in rows:
        raise GalaError(f"Table 2's joint row trains the tiny planner with TriCL; the "
                        f"{backend} backend has no joint training (drop --rows joint)")
    if rows is None:
        print(f"[ablations] {backend} backend: the joint row (tiny planner only) is left out")
    return rows or [r.key for r in ROWS if r.key != "joint"]


def ablations_command(args: argparse.Namespace) -> None:
    from pathlib import Path

    from gala_core.pipeline import ablations

    extra = list(args.overrides)
    if args.benchmark:
        extra.insert(0, f"benchmark=[{','.join(args.benchmark)}]")
    if args.action != "report":
        args.rows = grid_rows(args.rows, extra)
    if args.action == "report":
        ablations.report(Path.cwd(), args.out, args.prefix, args.split, args.n_boot)
    elif args.action == "queue":
        cells = ablations.grid(args.rows, args.seeds, args.prefix, extra)
        queued = ablations.queue(cells, Path.cwd())
        print(f"[ablations] queued {len(queued)} of {len(cells)} experiments; run them with "
              "`dvc exp run --run-all`, then `gala ablations report`")
    else:
        ablations.run_grid(Path.cwd(), args.rows, args.seeds, extra, args.prefix, args.jobs,
                           args.out, args.split, args.n_boot)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "inspect":
        return run_guarded(lambda: inspect_artifact(args.path, args.rows))
    if args.command == "evaluate":
        return run_guarded(lambda: evaluate_command(args.dataset, args.plans, args.out,
                                                    args.params, agreement=args.agreement))
    if args.command == "demo-data":
        return run_guarded(lambda: demo_data_command(args.out, args.n, args.seed, args.params,
                                                     frames=not args.no_frames))
    if args.command == "ablations":
        return run_guarded(lambda: ablations_command(args))
    return 1  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
