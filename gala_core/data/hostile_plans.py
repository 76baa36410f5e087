"""Hostile plan texts: what the plan parser and `gala evaluate` must survive in bounded time.

The same set feeds ``tests/test_plans.py`` (the parse is bounded and records each cut) and
``measure/bench_hostile_plans.py`` (each costs the evaluate path no more than a gold plan).
"""

from __future__ import annotations

import random


def hostile_plans() -> dict[str, str]:
    """Name -> plan text. Deterministic."""
    rng = random.Random(0)
    return {
        "one_line_100k_word": "a" * 100_000,
        "one_line_100k_unclosed_calls": "walk_to(" + "table " * 16_666,
        "ten_thousand_lines": "\n".join(f"grab(object_{i})" for i in range(10_000)),
        "binary_bytes": bytes(rng.randrange(256) for _ in range(50_000)).decode("latin-1"),
        "emoji": "\U0001F34E(\U0001F34C) " * 5_000 + "walk_to(\U0001F3E0)\n" * 100,
        "unbalanced_brackets": "walk_to(" * 10_000 + ")" * 7 + "((((]]]]" * 2_000,
    }
