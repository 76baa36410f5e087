"""Benchmark: area-label and counterfactual-score default backends at 10x-30x ActPlan-1K scale.

Builds synthetic inputs (no dataset needed): 10,000 hyperedges of 1-6 members over a label
vocabulary of ``--labels`` distinct labels, and 100,000 (label, attribute, task) rows over
``--tasks`` distinct task descriptions made of template sentences. Times, on the same
machine and run:

- loading MiniLM (once, shared by both);
- area-label: fitting the labeller on half the hyperedges' labels and labelling all 10,000;
- counterfactual-score: the features of all 100,000 rows, fitting the scorer on half of
  them and scoring all.

Each distinct text is embedded once, so the cost follows the distinct labels / sentences /
attributes, printed beside the times.

    python measure/bench_semantics.py [--hyperedges 10000] [--attributes 100000]
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]

NOUNS = ["cup", "plate", "bowl", "towel", "book", "lamp", "shoe", "sock", "box", "bottle", "jar",
         "knife", "fork", "spoon", "pan", "pot", "brush", "rag", "bucket", "basket", "pillow",
         "blanket", "candle", "toy", "pen", "pencil", "folder", "sweater", "shirt", "hat",
         "apple", "bread", "cheese", "cookie", "egg", "carrot", "onion", "tomato", "lemon",
         "sponge", "soap", "detergent", "broom", "mop", "hammer", "nail", "screw", "tape",
         "scissors", "newspaper", "magazine", "plant", "vase", "clock", "phone", "remote",
         "charger", "cable", "bag", "backpack", "umbrella", "glove", "scarf", "ball", "bat"]
ADJECTIVES = ["", "small", "large", "red", "blue", "green", "wooden", "plastic", "metal",
              "glass", "paper", "ceramic", "old", "new", "kitchen", "garden", "bath", "desk",
              "travel", "party", "winter", "summer", "baby", "office", "spare", "dish",
              "cleaning", "coffee", "tea", "water", "wine", "laundry"]
FURNITURE = ["table", "countertop", "shelf", "cabinet", "bed", "sofa", "floor", "sink",
             "electric refrigerator", "dishwasher", "desk", "chair"]
STATES = ["burnt", "stained", "dusty", "frozen", "open", "not open", "sliced", "not sliced",
          "soaked", "not soaked", "cooked", "toggled_on"]
ROOMS = ["kitchen", "living_room", "bedroom", "bathroom", "dining_room", "garage"]
AREA_TAXONOMY = {"kitchen": ["kitchen"], "living room": ["living_room"], "bedroom": ["bedroom"],
                 "bathroom": ["bathroom"], "dining room": ["dining_room"], "garage": ["garage"],
                 "storage room": ["storage_room"], "office": ["home_office"]}


def _labels(n: int, rng: random.Random) -> list[str]:
    combos = sorted({f"{a} {b}".strip() for a in ADJECTIVES for b in NOUNS})
    rng.shuffle(combos)
    return combos[:n]


def _task(labels: list[str], rng: random.Random) -> str:
    picked = rng.sample(labels, 6)
    where = rng.sample(FURNITURE, 3)
    return " ".join([
        f"The task goal is to tidy the {rng.choice(ROOMS).replace('_', ' ')}.",
        f"There are a {picked[0]} and a {picked[1]} on the {where[0]}.",
        f"A {picked[2]} is inside the {where[1]}.",
        f"There is also a {picked[3]} on the {where[2]}.",
        f"The {picked[4]} is {rng.choice(STATES)}.",
        f"The goal is to place the {picked[0]} and the {picked[5]} on the {where[0]}.",
    ])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hyperedges", type=int, default=10_000)
    ap.add_argument("--attributes", type=int, default=100_000)
    ap.add_argument("--labels", type=int, default=2_000, help="distinct labels")
    ap.add_argument("--tasks", type=int, default=1_000,
                    help="distinct task descriptions (6 sentences each; default: 100 "
                         "attributes per description)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (default 1, as the stages: faster on a busy 2-core machine)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)

    from gala_core.params import compose
    from gala_core.pipeline.counterfactual_score import _feature_config
    from gala_core.scene.areas import AreaTaxonomy, EmbeddingAreaLabeller
    from gala_core.scene.counterfactual import LogisticScorer, features

    t0 = time.perf_counter()
    from gala_core.embeddings import TextEmbedder

    embedder = TextEmbedder(num_threads=args.threads)
    t_load = time.perf_counter() - t0
    print(f"MiniLM load: {t_load:.1f} s; torch threads {args.threads}; load average "
          f"{os.getloadavg()[0]:.1f} (other jobs on the machine slow every time below)")

    labels = _labels(args.labels, rng)
    conf = compose(REPO_ROOT / "conf")

    # ------------------------------------------------------------- area-label
    acfg = conf["area_label"]
    edges = [[rng.choice(labels) for _ in range(rng.randint(1, 6))]
             for _ in range(args.hyperedges)]
    fit_examples = [(lab, rng.choice(list(AREA_TAXONOMY))) for e in edges[: len(edges) // 2]
                    for lab in e]
    t0, c0 = time.perf_counter(), time.process_time()
    labeller = EmbeddingAreaLabeller(
        AreaTaxonomy.from_cfg(AREA_TAXONOMY, "bench"), embedder,
        anchor_template=acfg["anchor_template"], temperature=acfg["temperature"],
        zero_shot_weight=acfg["zero_shot_weight"], neighbours=acfg["neighbours"],
        neighbour_temperature=acfg["neighbour_temperature"], prior_weight=acfg["prior_weight"])
    labeller.fit(fit_examples)
    out = labeller.label(edges)
    t_area, c_area = time.perf_counter() - t0, time.process_time() - c0
    assert len(out) == len(edges) and all(a is not None for a, _ in out)
    distinct = len({lab for e in edges for lab in e})
    print(f"area-label: {len(edges):,} hyperedges ({distinct:,} distinct labels) fitted and "
          f"labelled in {t_area:.1f} s wall, {c_area:.1f} s CPU "
          f"({'under' if t_area < 60 else 'OVER'} 60 s)")

    # ------------------------------------------------------------- counterfactual-score
    ccfg = conf["counterfactual"]
    tasks = [_task(labels, rng) for _ in range(args.tasks)]
    attributes = STATES + [f"ontop {f.replace(' ', '_')}.n.01_1" for f in FURNITURE] + \
        [f"inside {f.replace(' ', '_')}.n.01_1" for f in FURNITURE] + \
        [f"inroom {r}" for r in ROOMS]
    items = [(rng.choice(labels), rng.choice(attributes), rng.choice(tasks))
             for _ in range(args.attributes)]
    y = [rng.random() < 0.2 for _ in items]
    t0, c0 = time.perf_counter(), time.process_time()
    x = features(items, embedder, _feature_config(ccfg))
    half = len(items) // 2
    scorer = LogisticScorer(ccfg["C"]).fit(x[:half], y[:half])
    r = scorer.predict(x)
    t_cf, c_cf = time.perf_counter() - t0, time.process_time() - c0
    assert r.shape == (len(items),) and np.all((r >= 0) & (r <= 1))
    n_sent = len({s for t in tasks for s in t.split(". ")})
    print(f"counterfactual-score: {len(items):,} attributes ({len({i[0] for i in items}):,} "
          f"labels, {n_sent:,} sentences, {len(attributes)} attributes distinct) featurised, "
          f"fitted and scored in {t_cf:.1f} s wall, {c_cf:.1f} s CPU "
          f"({'under' if t_cf < 60 else 'OVER'} 60 s)")
    return 0 if t_area < 60 and t_cf < 60 else 1


if __name__ == "__main__":
    sys.exit(main())
