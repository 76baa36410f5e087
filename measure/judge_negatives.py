"""How the committed Corr judge treats unfinished gold plans (issue 15, part 2 targets).

Scores, with the evaluate stage's own code and ``params.yaml``'s ``evaluate`` section, the
gold plans of style 2 against the style-1 reference (as ``gold_2_vs_1``) whole, cut in half
(the first half of the steps) and with every placing step removed, and reports per split the
share of the whole ones judged correct and, where the whole one is judged correct, the share of
the unfinished ones judged incorrect (target: >= 90 %). Val is measured, never tuned on.

    python measure/judge_negatives.py [--root DATA] [--json results/judge_negatives.json]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from gala_core.benchmarks.registry import load_dataset  # noqa: E402
from gala_core.data.plans import parse_step  # noqa: E402
from gala_core.evaluation import metrics as ev  # noqa: E402
from gala_core.params import conf_section  # noqa: E402
from gala_core.provenance import stamp, write_results  # noqa: E402

PLACING = ("place_inside", "place_on_top", "place_next_to", "place_under", "place_on_floor")


def variants(steps: list[str]) -> dict[str, list[str]]:
    """whole, cut_in_half, no_placing versions of one plan."""
    return {"whole": list(steps), "cut_in_half": list(steps[: len(steps) // 2]),
            "no_placing": [s for s in steps if parse_step(s).verb not in PLACING]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=os.environ.get("ACTPLAN1K_ROOT",
                                                     str(REPO.parent / "shared" / "actplan1k")))
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(a.params).read_text())["evaluate"]
    samples, _ = load_dataset("actplan1k", a.root, conf_section("benchmarks.actplan1k.prepare",
                                                            ["benchmark=[actplan1k]"]),
                              progress=False)
    samples = [s for s in samples if s["gold_2"] and s["gold_1"]]
    refs = {s["sample_id"]: s["gold_1"] for s in samples}
    corr: dict[str, dict[str, float | None]] = {}
    for name in ("whole", "cut_in_half", "no_placing"):
        plans = {s["sample_id"]: variants(s["gold_2"])[name] for s in samples}
        rows = ev.score_samples(samples, plans, refs, cfg, progress=False, desc=name)
        corr[name] = {r["sample_id"]: r["corr"] for r in rows if r["excluded"] is None}
    split_of = {s["sample_id"]: s["split"] for s in samples}
    report: dict = {**stamp(), "judge": cfg.get("judge"),
                    "judge_model": cfg.get("judge_model") or "gala_core/resources/corr_judge.json",
                    "splits": {}}
    for split in sorted(set(split_of.values())):
        ids = [i for i in corr["whole"] if split_of[i] == split]
        accepted = [i for i in ids if corr["whole"][i] == 1.0]
        block = {"n": len(ids), "whole_judged_correct": round(len(accepted) / len(ids), 4)}
        for name in ("cut_in_half", "no_placing"):
            rejected = [i for i in accepted if corr[name].get(i) == 0.0]
            block[f"{name}_judged_incorrect_where_whole_correct"] = (
                round(len(rejected) / len(accepted), 4) if accepted else None)
        report["splits"][split] = block
        print(split, json.dumps(block))
    if a.json:
        write_results(a.json, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
