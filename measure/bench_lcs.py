"""Benchmark: batched LCS (gala_core.evaluation.lcs) vs upstream's re-embed-every-cell algorithm.

Scores every shipped (plan, gold) pair of ``bleu-cls/data/finetuning_data.jsonl`` with
``gala_core.evaluation.lcs.lcs_scores`` (timed from model load on), scores a small random sample with
``gala_core/evaluation/upstream_lcs.py``, asserts both agree to 1e-6 on that sample and prints the
per-pair times and the speed-up.

    python measure/bench_lcs.py [--root DATA_ROOT] [--sample 3] [--seed 0] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path,
                        default=Path(os.environ.get("ACTPLAN1K_ROOT",
                                                    REPO_ROOT.parent / "shared" / "actplan1k")),
                        help="ActPlan-1K data root (default: $ACTPLAN1K_ROOT or "
                             "../shared/actplan1k beside the repo)")
    parser.add_argument("--sample", type=int, default=3,
                        help="pairs scored with the upstream algorithm (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed for the upstream sample")
    parser.add_argument("--tolerance", type=float, default=1e-6)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads for the embedder (default 1: fastest on a "
                             "shared 2-core machine; 2 is faster when both cores are idle)")
    args = parser.parse_args(argv)

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    from gala_core.errors import GalaError
    from gala_core.evaluation.lcs import finetuning_lcs_pairs, lcs_scores

    try:
        from gala_core.benchmarks.actplan1k.dataset import load_instances

        pairs = finetuning_lcs_pairs(load_instances(args.root, progress=False)[0])
    except GalaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    n_cells = sum(len(p.candidate) * len(p.reference) for p in pairs)
    print(f"{len(pairs)} (plan, gold) pairs, {n_cells} DP cells, "
          f"{len({s for p in pairs for s in (*p.candidate, *p.reference)})} distinct steps")

    t0 = time.perf_counter()
    from gala_core.embeddings import TextEmbedder

    embedder = TextEmbedder(num_threads=args.threads)  # fresh: model load is timed too
    t_load = time.perf_counter() - t0
    ours = lcs_scores([(p.candidate, p.reference) for p in pairs], embedder)
    t_ours = time.perf_counter() - t0
    print(f"ours: all {len(pairs)} pairs in {t_ours:.2f} s (model load {t_load:.2f} s, "
          f"{args.threads} thread(s), load average {os.getloadavg()[0]:.1f}), "
          f"{t_ours / len(pairs) * 1e3:.2f} ms/pair")

    from gala_core.evaluation.upstream_lcs import UpstreamLCS

    rng = random.Random(args.seed)
    sample = rng.sample(range(len(pairs)), min(args.sample, len(pairs)))
    upstream = UpstreamLCS(embedder.model)
    t_up = 0.0
    max_diff = 0.0
    for k in sample:
        p = pairs[k]
        t1 = time.perf_counter()
        ref_score = upstream.score(p.candidate, p.reference)
        dt = time.perf_counter() - t1
        t_up += dt
        diff = abs(ref_score - ours[k])
        max_diff = max(max_diff, diff)
        print(f"  upstream pair {k} ({len(p.candidate)}x{len(p.reference)} steps): "
              f"{ref_score:.6f} vs ours {ours[k]:.6f} in {dt:.2f} s")
        assert diff <= args.tolerance, f"pair {k}: upstream {ref_score} != ours {ours[k]}"
    if sample:
        per_pair = t_up / len(sample)
        est_all = per_pair * len(pairs)
        print(f"upstream: {per_pair:.2f} s/pair on {len(sample)} pairs "
              f"({upstream.similarity_calls} is_similar calls), ~{est_all / 60:.1f} min "
              f"extrapolated to all pairs")
        print(f"max |upstream - ours| on the sample: {max_diff:.2e}")
        print(f"speed-up (per pair, ours incl. model load): {est_all / t_ours:.0f}x")
    print(f"mean LCS score: {sum(ours) / len(ours):.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
