"""Area-label accuracy per benchmark (object and hyperedge level), and the labeller's
candidates chosen on train out of fold.

For each ``--benchmark`` (demo, actplan1k, alfred) the stage inputs of ``area-label``
(``samples.parquet``, ``hyperedges.parquet``) are made in ``--work`` by the stage functions
(``demo-data`` first for the generated households), with ``conf/`` composed for that benchmark
alone; a rerun reuses what is there. Then every ``--candidate`` (a set of ``area_label.*``
overrides; the first is today's default) is scored on the train split out of fold: the
train samples' activities, sorted, are dealt out to ``--folds`` folds (the stage's own
``train_cv`` grouping), each fold is labelled by a labeller fitted on the others.

Accuracy is read at two levels: a hyperedge is right when its label covers its reference room
(the members' majority ``inroom``, what ``metrics/area_label.json`` reports), an object when
its hyperedge's label covers the object's own reference room (what a reader of G_k sees of
each object). Objects and hyperedges without a reference room are left out.

The rule, fixed before any candidate ran (``choose``): the candidate with the highest mean,
over the benchmarks, of its train out-of-fold object-level accuracy, if that beats the first
candidate's by more than ``--margin``; otherwise the first. Val is read once, after the
choice, for the first candidate and the chosen one only. Usage:

    python measure/area_label_accuracy.py --work /tmp/area_work --json results/area_label.json
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCHMARKS = ("demo", "actplan1k", "alfred")
ROOTS = {"actplan1k": REPO.parent / "shared" / "actplan1k",
         "alfred": REPO.parent / "shared" / "alfred"}


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    return own.ru_utime + own.ru_stime


def stage_params(name: str, work: Path, overrides: list[str] = ()) -> dict:
    """conf/ composed for benchmark ``name`` alone, its root in ``work`` (demo, generated
    there) or beside the repository (``../shared/<name>``), plus ``overrides``."""
    from gala_core.params import benchmark_params

    root = work / name / "households" if name == "demo" else ROOTS[name]
    return benchmark_params(name, [f"benchmarks.{name}.root={Path(root).resolve()}",
                                   *overrides], REPO / "conf")


def build_inputs(name: str, work: Path) -> Path:
    """``work/<name>`` with samples.parquet and hyperedges.parquet (made when missing)."""
    from gala_core.pipeline.cluster import cluster
    from gala_core.pipeline.detect import detect
    from gala_core.pipeline.prepare import prepare

    d = work / name
    d.mkdir(parents=True, exist_ok=True)
    params = stage_params(name, work)
    steps = []
    if name == "demo":
        from gala_core.pipeline.demo_data import demo_data

        steps.append(("demo-data", d / "households" / "manifest.json",
                      lambda: demo_data(params, d / "households", progress=False)))
    steps += [
        ("prepare", d / "samples.parquet",
         lambda: prepare(params, d / "samples.parquet", d / "metrics/prepare.json")),
        ("detect", d / "objects.parquet",
         lambda: detect(params, d / "samples.parquet", d / "objects.parquet",
                        d / "detect_report.parquet")),
        ("cluster", d / "hyperedges.parquet",
         lambda: cluster(params, d / "objects.parquet", d / "hyperedges.parquet",
                         d / "incidence.parquet", d / "metrics/cluster.json")),
    ]
    for stage, made, run in steps:
        if made.exists():
            continue
        t0, c0 = time.perf_counter(), _cpu_seconds()
        run()
        print(f"== {name} {stage}: {time.perf_counter() - t0:.1f}s wall, "
              f"{_cpu_seconds() - c0:.1f}s CPU", flush=True)
    return d


# today's default first; then a grid over the prior weight and the two member weights,
# fixed before any candidate ran
DEFAULT_CANDIDATES = tuple(
    f"p{p}_s{sw}_i{iw}:area_label.prior_weight={p},area_label.support_weight={sw},"
    f"area_label.informative_weight={iw}"
    for p in (1.0, 0.5, 2.0, 0.0) for sw in (0.0, 2.0, 4.0, 8.0) for iw in (0.0, 2.0))


def parse_candidate(text: str) -> tuple[str, list[str]]:
    name, _, overrides = text.partition(":")
    if not name:
        raise SystemExit(f"--candidate {text!r}: give it as name:key=value,key=value")
    return name, [o for o in overrides.split(",") if o]


class Bench:
    """One benchmark's area-label inputs and truth, read once."""

    def __init__(self, name: str, d: Path, params: dict):
        from gala_core.data import schema
        from gala_core.data.io import read_table
        from gala_core.pipeline.area_label import reference_rooms
        from gala_core.scene.areas import AreaTaxonomy

        self.name = name
        self.taxonomy = AreaTaxonomy.from_cfg(params["area_label"]["taxonomy"], "area_label")
        samples = read_table(d / "samples.parquet", schema.SAMPLES).to_pylist()
        self.edges = read_table(d / "hyperedges.parquet", schema.HYPEREDGES).to_pylist()
        self.split_of = {s["sample_id"]: s["split"] for s in samples}
        self.activity_of = {s["sample_id"]: s["activity"] for s in samples}
        self.ref, self.scene, self.members = reference_rooms(samples, self.edges)
        self.labels = [e["member_labels"] for e in self.edges]

    def idx(self, split: str) -> list[int]:
        return [i for i, e in enumerate(self.edges) if self.split_of[e["sample_id"]] == split]

    def accuracy(self, pred: dict[int, str | None]) -> dict:
        """Hyperedge- and object-level accuracy of ``pred`` (hyperedge index -> area)."""
        from gala_core.scene.areas import area_accuracy, object_accuracy

        order = sorted(pred)
        edge = area_accuracy([pred[i] for i in order], [self.ref[i] for i in order],
                             self.taxonomy)
        obj = object_accuracy([pred[i] for i in order], [self.members[i] for i in order],
                              self.taxonomy)
        return {"hyperedge": edge["accuracy"], "hyperedges": edge["n"],
                "object": obj["accuracy"], "objects": obj["n"]}


def labeller_for(bench: Bench, overrides: list[str], work: Path):
    from gala_core.pipeline.area_label import _embedding_labeller

    cfg = stage_params(bench.name, work, overrides)["area_label"]
    return _embedding_labeller(cfg, bench.taxonomy)


def oof(bench: Bench, labeller, folds: int) -> dict[int, str | None]:
    """Train hyperedge -> area when each fold of activities is labelled by a labeller fitted
    on the other folds (the sorted activities dealt out in turn, as the stage's train_cv)."""
    from gala_core.pipeline.area_label import _fit_examples

    train = {sid for sid, sp in bench.split_of.items() if sp == "train"}
    activities = sorted({bench.activity_of[sid] for sid in train})
    fold_of = {a: k % folds for k, a in enumerate(activities)}
    idx = bench.idx("train")
    pred: dict[int, str | None] = {}
    for fold in range(min(folds, len(activities))):
        held = [i for i in idx if fold_of[bench.activity_of[bench.edges[i]["sample_id"]]] == fold]
        rest = {sid for sid in train if fold_of[bench.activity_of[sid]] != fold}
        labeller.fit(*_fit_examples(rest, bench.scene, bench.taxonomy))
        for i, (area, _) in zip(held, labeller.label([bench.labels[i] for i in held])):
            pred[i] = area
    return pred


def split_pred(bench: Bench, labeller, split: str) -> dict[int, str | None]:
    """``split``'s hyperedge -> area from a labeller fitted on the whole train split."""
    from gala_core.pipeline.area_label import _fit_examples

    train = {sid for sid, sp in bench.split_of.items() if sp == "train"}
    labeller.fit(*_fit_examples(train, bench.scene, bench.taxonomy))
    idx = bench.idx(split)
    return dict(zip(idx, (a for a, _ in labeller.label([bench.labels[i] for i in idx]))))


def choose(candidates: dict[str, dict], margin: float) -> str:
    """The rule of the module docstring: best mean train-OOF object accuracy over the
    benchmarks, if it beats the first candidate's by more than ``margin``."""
    names = list(candidates)
    mean = {n: candidates[n]["train_oof_object_mean"] for n in names}
    best = max(names, key=lambda n: (mean[n], -names.index(n)))
    return best if mean[best] > mean[names[0]] + margin else names[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", required=True, help="scratch folder for the stage inputs")
    ap.add_argument("--benchmark", action="append", default=None, choices=BENCHMARKS)
    ap.add_argument("--candidate", action="append", default=None,
                    help="name:key=value,... (area_label overrides; the first is the reference)")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--margin", type=float, default=0.002,
                    help="how much a candidate's mean OOF object accuracy must beat the first's")
    ap.add_argument("--inputs-only", action="store_true")
    ap.add_argument("--json", default=None, help="write the results file here")
    args = ap.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    torch.set_num_threads(1)
    if args.json:  # the results file names the commit it ran at
        from gala_core.provenance import require_clean

        require_clean(REPO, "measure/area_label_accuracy.py --json")
    work = Path(args.work).resolve()
    names = args.benchmark or list(BENCHMARKS)
    candidates = [parse_candidate(c) for c in (args.candidate or DEFAULT_CANDIDATES)]
    cwd = os.getcwd()
    os.chdir(REPO)  # model paths resolve as under `dvc repro`
    t0, c0 = time.perf_counter(), _cpu_seconds()
    try:
        benches = {n: Bench(n, build_inputs(n, work), stage_params(n, work)) for n in names}
        if args.inputs_only:
            return 0
        report: dict = {"benchmarks": names, "folds": args.folds, "margin": args.margin,
                        "fold_grouping": "activity", "candidates": {}}
        for cname, overrides in candidates:
            cells = {}
            for n, bench in benches.items():
                cells[n] = bench.accuracy(oof(bench, labeller_for(bench, overrides, work),
                                              args.folds))
            mean = round(sum(c["object"] for c in cells.values()) / len(cells), 4)
            report["candidates"][cname] = {"overrides": overrides, "train_oof": cells,
                                           "train_oof_object_mean": mean}
            print(f"== {cname}: OOF object " + " ".join(
                f"{n} {c['object']:.4f}" for n, c in cells.items()) + f" mean {mean:.4f}; "
                "hyperedge " + " ".join(f"{n} {c['hyperedge']:.4f}" for n, c in cells.items()),
                flush=True)
        chosen = choose(report["candidates"], args.margin)
        report["chosen"] = chosen
        print(f"== chosen on train: {chosen}", flush=True)
        # val, read once: today's default and the chosen candidate
        report["val"] = {}
        for cname, overrides in candidates:
            if cname not in (candidates[0][0], chosen):
                continue
            report["val"][cname] = {
                n: {**bench.accuracy(split_pred(bench, labeller_for(bench, overrides, work),
                                                "val")),
                    "majority_area_object": bench.accuracy(
                        dict.fromkeys(bench.idx("val"), _majority(bench)))["object"]}
                for n, bench in benches.items()}
            print(f"== val {cname}: " + " ".join(
                f"{n} object {c['object']:.4f} hyperedge {c['hyperedge']:.4f}"
                for n, c in report["val"][cname].items()), flush=True)
    finally:
        os.chdir(cwd)
    report["wall_s"] = round(time.perf_counter() - t0, 1)
    report["cpu_s"] = round(_cpu_seconds() - c0, 1)
    print(f"== {report['wall_s']}s wall, {report['cpu_s']}s CPU")
    if args.json:
        from gala_core.provenance import write_results

        write_results(args.json, report)
    return 0


def _majority(bench: Bench) -> str | None:
    """The train split's most common area of its objects (ties: alphabetical), a baseline."""
    import collections

    counts = collections.Counter(bench.taxonomy.area_of_room(r) for i in bench.idx("train")
                                 for r in bench.members[i])
    counts.pop(None, None)
    return min(counts, key=lambda a: (-counts[a], a)) if counts else None


if __name__ == "__main__":
    sys.exit(main())
