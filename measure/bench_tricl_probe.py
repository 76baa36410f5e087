"""TriCL's room probe on unseen activities: pick the TriCL config on train alone, then read val.

The room probe (:mod:`gala_core.tricl.probe`) fits a linear readout from node embeddings to
the object's reference room. This script asks, for each candidate ``tricl`` config (Hydra
overrides of ``conf/``), whether TriCL's node embeddings w_i carry the room better than the raw
text embeddings E_θ(c_i) *on activities TriCL never saw*, and chooses the config on train only:

- **Out-of-fold on train** (the selection criterion). Train instances are split into
  ``--folds`` folds by activity (``GroupKFold``). For each fold, TriCL trains on the graphs of
  the other folds only (``inductive``: the held-out fold plays val, whose graphs the default
  ``train_splits: [train]`` never trains on), every train instance is encoded, the probe (its C
  picked by activity-grouped CV inside the fitting folds, as the stage does) fits on the other
  folds' nodes and scores the held-out fold's. A candidate with ``train_splits`` that include
  val is ``transductive``: TriCL sees val's graphs without labels, so its out-of-fold run trains
  TriCL on every train graph, the held-out fold's included (still without its labels), the same
  way. The text probe runs on the same folds.
- **Choice** (greedy forward selection): the single factor with the best out-of-fold TriCL
  accuracy, then each other factor that beat the default, best first, added when the
  combination scores higher out of fold; the default stays when no factor beats it.
- **Val, once per final config**: the ``tricl-encode`` stage itself runs with the default and
  with the chosen config (artifacts to a temporary folder), and its ``probe.val`` is reported.
  Val chooses nothing.

Writes ``results/tricl_probe.json`` (git revision, params hash, wall time, every candidate's
out-of-fold TriCL and text accuracy, the choice, the val figures).

    python measure/bench_tricl_probe.py [--folds 3] [--only NAME ...]

Needs ``data/actplan1k/{samples,objects,hyperedges,incidence,areas,attribute_scores}.parquet``
(``dvc repro counterfactual-score@actplan1k area-label@actplan1k`` with ActPlan-1K enabled).
Single-threaded (``tricl.num_threads``); about 2 CPU minutes per candidate with 3 folds.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.provenance import stamp, write_results  # noqa: E402

BENCHMARK = "actplan1k"
# (name, Hydra overrides of conf/): the default first; one factor per candidate, then the
# combinations the single factors point to
# Every candidate is inductive (TriCL trains on train's graphs only, as every benchmark does by
# default); "default" is ActPlan-1K's conf (its views without feature masks, chosen on train in
# an earlier round at alpha 0.5), the others change one factor of it. The views come first: at
# masks of 0 and 0.2 most nodes see nearly the same input in both views.
CANDIDATES: list[tuple[str, list[str]]] = [
    ("default", []),
    # ActPlan-1K sets the feature masks itself: its own keys are the ones to override
    ("feature_mask_0.2", ["benchmarks.actplan1k.tricl.views.node_feature_mask=0.2",
                          "benchmarks.actplan1k.tricl.views.hyperedge_feature_mask=0.2"]),
    ("feature_mask_0.4", ["benchmarks.actplan1k.tricl.views.node_feature_mask=0.4",
                          "benchmarks.actplan1k.tricl.views.hyperedge_feature_mask=0.4"]),
    ("incidence_mask_0.4", ["tricl.views.incidence_mask=0.4"]),
    ("node_skip", ["tricl.node_skip=true"]),
    ("text_residual", ["tricl.text_residual=true"]),
    ("alpha_half", ["tricl.alpha_g=0.5", "tricl.alpha_m=0.5"]),  # the earlier, non-paper weights
    ("epochs_20", ["tricl.epochs=20"]),
    ("epochs_0", ["tricl.epochs=0"]),           # reference only: the untrained encoder
    ("tau_0.2", ["tricl.tau_n=0.2", "tricl.tau_g=0.2", "tricl.tau_m=0.2"]),
    ("tau_0.5", ["tricl.tau_n=0.5", "tricl.tau_g=0.5", "tricl.tau_m=0.5"]),
    ("width_512", ["tricl.hidden_dim=512", "tricl.proj_dim=512"]),
    ("proj_64", ["tricl.proj_dim=64"]),
]


# scored for reference, never chosen: an untrained encoder is no TriCL (and its D scores nothing)
REFERENCE_ONLY = {"epochs_0"}
SELECTION = ("greedy forward selection on the activity-grouped out-of-fold TriCL probe accuracy "
             "on train: the best single factor, then each other factor that beat the default "
             "(best first) added when the combination scores higher; the default when no factor "
             "beats it; epochs_0 is scored for reference only")


def override_keys(overrides: list[str]) -> set[str]:
    return {o.split("=", 1)[0] for o in overrides}


def combine(candidates: dict[str, dict], run) -> list[str]:
    """The overrides chosen by :data:`SELECTION` from the single-factor ``candidates``;
    ``run(name, overrides)`` scores a new combination (and records it in ``candidates``)."""
    base = candidates["default"]["tricl"]
    better = sorted((n for n, c in candidates.items()
                     if c["tricl"] > base and n not in REFERENCE_ONLY),
                    key=lambda n: -candidates[n]["tricl"])
    if not better:
        return []
    names = [better[0]]
    chosen, score = list(candidates[names[0]]["overrides"]), candidates[names[0]]["tricl"]
    for name in better[1:]:
        extra = candidates[name]["overrides"]
        if override_keys(extra) & override_keys(chosen):  # two values of one setting
            continue
        trial = run("+".join([*names, name]), chosen + extra)
        if trial > score:
            chosen, score, names = chosen + extra, trial, [*names, name]
    return chosen


def params_hash(params: dict) -> str:
    """sha256 (16 hex) of what the probe depends on: the tricl section and the benchmark."""
    used = {"tricl": params.get("tricl"), "dataset": params.get("dataset")}
    return hashlib.sha256(json.dumps(used, sort_keys=True).encode()).hexdigest()[:16]


def stage_paths(data: Path) -> dict[str, Path]:
    from gala_core.tricl.instances import input_paths

    paths = {f"{name}_path": path for name, path in input_paths(data).items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise SystemExit(f"missing {', '.join(missing)}: run `python -m gala_core.params "
                         f"'benchmark=[{BENCHMARK}]'` then `dvc repro counterfactual-score@"
                         f"{BENCHMARK} area-label@{BENCHMARK}`")
    return paths


def fold_of_samples(train_samples: list[dict], activity_of: dict[str, str], folds: int) -> dict:
    """sample_id -> fold (0..folds-1) of every train instance, GroupKFold on its activity."""
    import numpy as np
    from sklearn.model_selection import GroupKFold

    train = [s["sample_id"] for s in train_samples]
    groups = np.array([activity_of[sid] for sid in train], dtype=object)
    out = {}
    for fold, (_, held) in enumerate(GroupKFold(n_splits=folds).split(train, groups=groups)):
        out.update({train[i]: fold for i in held})
    return out


def held_out_accuracy(features, rooms, groups, fit_rows, held_rows, probe_kw) -> float | None:
    """Accuracy on ``held_rows`` of the stage's probe fit on ``fit_rows`` (C by grouped CV
    inside them)."""
    import numpy as np

    from gala_core.tricl.probe import probe_accuracy

    rows = fit_rows | held_rows
    role = np.where(fit_rows[rows], "fit", "held")
    result = probe_accuracy(features[rows], list(np.asarray(rooms, dtype=object)[rows]),
                            list(role), list(np.asarray(groups, dtype=object)[rows]),
                            fit_split="fit", **probe_kw)
    return result.get("held", {}).get("accuracy")


def tricl_features(cfg: dict, graphs: list, train_on: list[int], in_dim: int):
    """Node embeddings w_i of every graph after training on ``graphs[train_on]``."""
    import numpy as np

    from gala_core.tricl.train import TrainParams, encode, train

    p = TrainParams.from_dict(cfg)
    model, _ = train([graphs[k] for k in train_on], in_dim, p, progress=False)
    encoded = encode(model, graphs, num_threads=p.num_threads, text_residual=p.text_residual)
    return np.concatenate([w.numpy() for w in encoded.nodes])


def out_of_fold(params: dict, train_set: dict, folds: int) -> dict:
    """Mean over folds of the held-out TriCL and text probe accuracy for one config
    (``train_set``: :func:`train_nodes`)."""
    import numpy as np

    from gala_core.tricl.train import TrainParams

    cfg = params["tricl"]
    transductive = any(split != "train" for split in cfg.get("train_splits", ["train"]))
    probe_cfg = cfg.get("probe") or {}
    probe_kw = {"C": probe_cfg.get("C", [0.01, 0.1, 1.0]), "folds": int(probe_cfg.get("folds", 3)),
                "max_iter": int(probe_cfg.get("max_iter", 300))}
    graphs, graph_fold = train_set["graphs"], train_set["graph_fold"]
    node_fold, rooms, groups = train_set["node_fold"], train_set["rooms"], train_set["groups"]
    per_fold, t0 = [], time.process_time()
    for fold in range(folds):
        held = node_fold == fold
        # inductive: the held-out fold's graphs stay out of TriCL's training, as val's do
        fit_graphs = [k for k, f in enumerate(graph_fold) if transductive or f != fold]
        w = tricl_features(cfg, graphs, fit_graphs, train_set["in_dim"])
        per_fold.append({
            "fold": fold, "held_nodes": int(held.sum()),
            "tricl": held_out_accuracy(w, rooms, groups, ~held, held, probe_kw),
            "text": text_accuracy(train_set, fold, probe_kw)})
    mean = {key: round(float(np.mean([f[key] for f in per_fold])), 4) for key in ("tricl", "text")}
    return {**mean, "transductive": transductive, "epochs": TrainParams.from_dict(cfg).epochs,
            "folds": per_fold, "cpu_s": round(time.process_time() - t0, 1)}


def text_accuracy(train_set: dict, fold: int, probe_kw: dict) -> float | None:
    """The text probe's held-out accuracy on ``fold`` (the same for every candidate that keeps
    the texts and the probe: computed once)."""
    key = (fold, json.dumps(probe_kw, sort_keys=True))
    cache = train_set.setdefault("text_cache", {})
    if key not in cache:
        held = train_set["node_fold"] == fold
        cache[key] = held_out_accuracy(train_set["text"], train_set["rooms"], train_set["groups"],
                                       ~held, held, probe_kw)
    return cache[key]


def train_nodes(inst, folds: int) -> dict:
    """The train instances' graphs, their activity fold, and per node: fold, reference room,
    activity and text features (the stage's own node order)."""
    import numpy as np

    train = [k for k, split in enumerate(inst.splits) if split == "train"]
    activity_of = dict(zip(inst.sample_ids, inst.activities))
    fold_of = fold_of_samples([{"sample_id": inst.sample_ids[k]} for k in train], activity_of,
                              folds)
    node_inst = inst.node_instance()
    rows = np.flatnonzero(np.isin(node_inst, train))
    return {"graphs": [inst.graphs[k] for k in train],
            "graph_fold": [fold_of[inst.sample_ids[k]] for k in train],
            "node_fold": np.array([fold_of[inst.sample_ids[k]] for k in node_inst[rows]]),
            "rooms": [inst.node_rooms[i] for i in rows],
            "groups": [inst.activities[k] for k in node_inst[rows]], "in_dim": inst.in_dim,
            "text": np.concatenate([inst.table[inst.graphs.node_ids[k]] for k in train])}


def stage_val(params: dict, paths: dict, embed) -> dict:
    """``probe`` of the tricl-encode stage run with ``params`` (artifacts thrown away)."""
    from gala_core.pipeline.tricl_encode import tricl_encode

    with tempfile.TemporaryDirectory() as tmp:
        metrics = tricl_encode(params, **paths, out_dir=tmp, metrics_out=None, embed=embed,
                               progress=False)
    return metrics["probe"]


def seed_check(out: Path, seeds: int, train_set: dict, folds: int, conf: Path) -> int:
    """The selection's noise: the default and the chosen config of ``out`` rescored out of fold
    with seeds 1..``seeds`` (seed 0 is the grid's own run)."""
    from gala_core.params import benchmark_params

    report = json.loads(out.read_text())
    check = {}
    for name in dict.fromkeys(["default", report["chosen"]]):
        overrides = report["candidates"][name]["overrides"]
        scores = [report["candidates"][name]["tricl"]]
        for seed in range(1, seeds + 1):
            params = benchmark_params(BENCHMARK, [*overrides, f"tricl.seed={seed}"], conf_dir=conf)
            scores.append(out_of_fold(params, train_set, folds)["tricl"])
            print(f"[seed {seed}] {name}: out-of-fold TriCL {scores[-1]}", flush=True)
        check[name] = {"tricl_by_seed": scores, "mean": round(sum(scores) / len(scores), 4)}
    report["seed_check"] = check
    write_results(out, report)
    print(f"wrote {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from gala_core.embeddings import shared_embedder
    from gala_core.params import benchmark_params
    from gala_core.pipeline.tricl_encode import sample_rooms
    from gala_core.tricl.instances import load_instances
    from gala_core.tricl.texts import TextParams

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--only", nargs="*", help="candidate names to run (default: all)")
    ap.add_argument("--no-val", action="store_true", help="skip the val figures (exploring)")
    ap.add_argument("--no-combine", action="store_true", help="single factors only")
    ap.add_argument("--seed-check", type=int, default=0, metavar="K",
                    help="only rescore the default and the chosen config of --out with tricl.seed "
                         "1..K (train out-of-fold), adding seed_check to --out")
    ap.add_argument("--out", default=str(REPO_ROOT / "results" / "tricl_probe.json"))
    ap.add_argument("--data", default=str(REPO_ROOT / "data" / BENCHMARK),
                    help="the folder of Step 1's ActPlan-1K artifacts (default: this checkout's)")
    args = ap.parse_args(argv)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    conf = REPO_ROOT / "conf"
    default = benchmark_params(BENCHMARK, conf_dir=conf)
    if default["tricl"].get("num_threads") != 1:
        raise SystemExit("tricl.num_threads must be 1 here (the grid is timed single-threaded)")
    paths = stage_paths(Path(args.data))
    embed = shared_embedder(default["tricl"].get("text_model")).encode
    inst = load_instances(TextParams.from_dict(default["tricl"].get("texts") or {}), **paths,
                          embed=embed, rooms=sample_rooms)
    train_set = train_nodes(inst, args.folds)
    print(f"{len(train_set['graphs'])} train instances, {int(sum(r is not None for r in train_set['rooms']))}"
          f" labelled train nodes, {args.folds} activity folds")
    if not any(r is not None for r in train_set["rooms"]):
        raise SystemExit(f"{args.data}: no train node has a reference room (the samples' BDDL "
                         "rooms): there is nothing to probe")

    if args.seed_check:
        return seed_check(Path(args.out), args.seed_check, train_set, args.folds, conf)
    wanted = set(args.only or [name for name, _ in CANDIDATES])
    candidates: dict[str, dict] = {}

    def run(name: str, overrides: list[str]) -> float:
        params = benchmark_params(BENCHMARK, overrides, conf_dir=conf)
        result = out_of_fold(params, train_set, args.folds)
        candidates[name] = {"overrides": overrides, **result}
        print(f"[{name}] out-of-fold TriCL {result['tricl']} vs text {result['text']} "
              f"({result['cpu_s']} CPU s)", flush=True)
        return result["tricl"]

    for name, overrides in CANDIDATES:
        if name in wanted:
            run(name, overrides)
    if not args.no_combine and "default" in candidates:
        chosen_overrides = combine(candidates, run)
    else:
        best = max((n for n in candidates if n not in REFERENCE_ONLY),
                   key=lambda n: candidates[n]["tricl"])
        chosen_overrides = candidates[best]["overrides"]
    best = next(n for n, c in candidates.items() if c["overrides"] == chosen_overrides)
    report = {**stamp(), "params_hash": params_hash(default),
              "benchmark": BENCHMARK, "folds": args.folds,
              "selection": SELECTION, "candidates": candidates, "chosen": best,
              "chosen_overrides": chosen_overrides}
    if not args.no_val:
        report["val"] = {}
        for name in dict.fromkeys(["default", best]):
            overrides = candidates[name]["overrides"]
            probe = stage_val(benchmark_params(BENCHMARK, overrides, conf_dir=conf), paths, embed)
            report["val"][name] = probe
            print(f"[val] {name}: TriCL {probe['val']['tricl']} vs text {probe['val']['text']}",
                  flush=True)
    report["wall_s"] = round(time.perf_counter() - t_wall, 1)
    report["cpu_s"] = round(time.process_time() - t_cpu, 1)
    out = Path(args.out)
    write_results(out, report)
    print(f"wrote {out} ({report['wall_s']} s wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
