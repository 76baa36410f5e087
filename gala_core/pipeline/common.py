"""Helpers shared by the stage functions: the one-line summary and problem digests."""

from __future__ import annotations


def summary(stage: str, text: str) -> None:
    """The one-line summary every stage prints at its end."""
    print(f"[{stage}] {text}", flush=True)


def summarise_problems(problems_by_sample: dict[str, list[str]], limit: int = 5) -> str:
    bad = {k: v for k, v in problems_by_sample.items() if v}
    if not bad:
        return "no problems"
    first = "; ".join(f"{k}: {v[0]}" for k, v in list(bad.items())[:limit])
    more = f" (+{len(bad) - limit} more)" if len(bad) > limit else ""
    return f"{len(bad)} with problems: {first}{more}"
