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


def peak_rss_mb() -> float:
    """Peak resident memory in MB of this process or its largest finished child (a launched
    training process), from the kernel's own accounting (``getrusage``; Linux reports kB)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return round(max(own, child) / 1024, 1)


def run_stage(stage: str, resources_out: str | None, fn) -> int:
    """Run a stage function as :func:`gala_core.errors.run_guarded` does, then write what it
    cost to ``resources_out`` (wall and CPU seconds, peak RSS): the stage's resource metrics,
    shown by ``dvc metrics show`` beside its results. Written only when the stage succeeds, so
    a failed run leaves no half-written metrics."""
    import json
    import os
    import time
    from pathlib import Path

    from gala_core.errors import run_guarded

    t0, cpu0 = time.perf_counter(), os.times()
    status = run_guarded(fn)
    if status == 0 and resources_out:
        cpu = os.times()
        used = {"stage": stage, "wall_s": round(time.perf_counter() - t0, 1),
                "cpu_s": round(sum(cpu[:4]) - sum(cpu0[:4]), 1), "peak_rss_mb": peak_rss_mb()}
        Path(resources_out).parent.mkdir(parents=True, exist_ok=True)
        Path(resources_out).write_text(json.dumps(used, indent=2) + "\n")
    return status
