"""Does D predict membership, or look it up? D's AUROC with the node's own incidence hidden.

Unmasked, a node's own hyperedge is in its input, so D(z_i, y_j) reads membership off the
incidence it is asked about. Here every node is scored with its incidences removed from the
graph D reads (``gala_core/tricl/masked.py``), and the figure is D's AUROC at ranking the
node's true Step 1 hyperedges above the other hyperedges of its scene (sklearn's
roc_auc_score over the (node, hyperedge) pairs of nodes with both kinds), beside the same
figure unmasked, for the untrained encoder (the control's seeded initialisation), and two
text-only baselines (no TriCL): the cosine of the node's text embedding with the hyperedge's
label (``text``), and with the mean of the label and the hyperedge's other members' texts
(``member_text``: what masked D sees, the rest of the scene).

Train, out of fold: train's instances are cut into ``tricl.knowledge.folds`` folds grouped by
activity (sklearn's GroupKFold); per fold TriCL trains on the other folds with the benchmark's
params (``tricl.*``, inductive) and scores the held-out fold. ``--val`` scores val once with
TriCL trained on all of train (the reported figure; nothing is chosen on it).

    python measure/tricl_masked_d.py --benchmark demo --data /path/to/data/demo \\
        --json results/tricl_masked_d_demo.json [--val]
"""

from __future__ import annotations

import argparse
import hashlib
import resource
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def sha16(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def score(model, graphs, index: list[int]) -> dict:
    """Masked, unmasked and text-cosine AUROC over the instances ``index``."""
    from gala_core.tricl import masked

    cases = {"masked": [], "unmasked": [], "text": [], "member_text": []}
    members = []
    for k in index:
        g = graphs[k]
        members.append(masked.members_of(g))
        cases["masked"].append(masked.masked_scores(model, g))
        cases["unmasked"].append(masked.unmasked_scores(model, g))
        cases["text"].append(masked.text_scores(g))
        cases["member_text"].append(masked.member_text_scores(g))
    return {name: masked.membership_auroc(s, members) for name, s in cases.items()}


def fit(graphs, index: list[int], in_dim: int, tp):
    from gala_core.tricl.instances import Subset
    from gala_core.tricl.train import train

    model, history = train(Subset(graphs, index), in_dim, tp, progress=False)
    return model, (round(history[-1]["loss"], 4) if history else None)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--benchmark", default="demo")
    ap.add_argument("--data", required=True, help="the benchmark's data folder (Step 1's files)")
    ap.add_argument("--json", required=True)
    ap.add_argument("--val", action="store_true", help="also score val once (train on all train)")
    ap.add_argument("--cache", default=None, help="E_θ's table of texts (default: <data>/tricl/"
                                                  ".cache/text_embeddings.npz when present)")
    args = ap.parse_args()

    from dataclasses import replace

    from sklearn.model_selection import GroupKFold

    from gala_core.params import benchmark_params
    from gala_core.provenance import require_clean, write_results
    from gala_core.tricl.instances import input_paths, load_instances
    from gala_core.tricl.settings import tricl_params
    from gala_core.tricl.texts import CachedEncoder, model_fingerprint
    from gala_core.tricl.train import build_model

    revision = require_clean(REPO, "measure/tricl_masked_d.py")
    data = Path(args.data)
    p = tricl_params(benchmark_params(args.benchmark))
    fit_split = p.train_splits[0]

    def load():
        from gala_core.embeddings import TextEmbedder

        return TextEmbedder(p.text_model).encode

    cache = Path(args.cache) if args.cache else data / "tricl" / ".cache" / "text_embeddings.npz"
    embed = CachedEncoder(cache, lambda: model_fingerprint(p.text_model), load)
    t0, c0 = time.perf_counter(), time.process_time()
    inst = load_instances(p.text, *input_paths(data).values(), embed)
    train_idx = [k for k, s in enumerate(inst.splits) if s == fit_split]
    groups = [inst.activities[k] for k in train_idx]
    folds = GroupKFold(n_splits=p.knowledge.folds)
    report: dict = {"benchmark": args.benchmark, "revision_measured": revision,
                    "inputs": {k: sha16(path) for k, path in input_paths(data).items()},
                    "tricl": {"epochs": p.train.epochs, "losses": list(p.train.losses),
                              "train_splits": p.train_splits, "folds": p.knowledge.folds,
                              "seed": p.train.seed},
                    "instances": {"train": len(train_idx)}, "folds": []}
    pooled: dict[str, dict[str, list]] = {}
    for f, (fit_pos, held_pos) in enumerate(folds.split(train_idx, groups=groups)):
        fit_idx = [train_idx[i] for i in fit_pos]
        held_idx = [train_idx[i] for i in held_pos]
        trained, final = fit(inst.graphs, fit_idx, inst.in_dim, p.train)
        untrained = build_model(inst.in_dim, replace(p.train, untrained=True))
        fold = {"fold": f, "fit_instances": len(fit_idx), "held_instances": len(held_idx),
                "final_loss": final, "trained": score(trained, inst.graphs, held_idx),
                "untrained": score(untrained, inst.graphs, held_idx)}
        report["folds"].append(fold)
        print(f"fold {f}: trained {fold['trained']}, untrained {fold['untrained']}",
              file=sys.stderr, flush=True)
        for enc in ("trained", "untrained"):
            for case, v in fold[enc].items():
                pooled.setdefault(f"{enc}/{case}", {"w": [], "auroc": [], "top1": []})
                if v["auroc"] is not None:
                    pooled[f"{enc}/{case}"]["w"].append(v["nodes"])
                    pooled[f"{enc}/{case}"]["auroc"].append(v["auroc"])
                    pooled[f"{enc}/{case}"]["top1"].append(v["top1"])
    # the folds' figures weighted by their scored nodes: one out-of-fold estimate per case
    report["train_oof"] = {key: {m: round(float(np.average(v[m], weights=v["w"])), 4)
                                 for m in ("auroc", "top1")} | {"nodes": int(sum(v["w"]))}
                           for key, v in pooled.items() if v["w"]}
    if args.val:
        val_idx = [k for k, s in enumerate(inst.splits) if s == "val"]
        trained, final = fit(inst.graphs, train_idx, inst.in_dim, p.train)
        untrained = build_model(inst.in_dim, replace(p.train, untrained=True))
        report["val"] = {"instances": len(val_idx), "final_loss": final,
                         "trained": score(trained, inst.graphs, val_idx),
                         "untrained": score(untrained, inst.graphs, val_idx)}
    report["cpu_s"] = round(time.process_time() - c0, 1)
    report["wall_s"] = round(time.perf_counter() - t0, 1)
    report["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    write_results(args.json, report)
    print(f"wrote {args.json}: train out of fold {report['train_oof']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
