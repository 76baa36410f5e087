"""ALFRED's planner rows from an evaluated workspace -> results/alfred_planner.{json,md}.

Reads ``<data>/eval/planner.json`` (retrieval, tiny greedy, tiny verified), ``<data>/eval/
metrics.json`` (the expert plans), ``<data>/metrics/{area_label,tricl}.json`` and, when given, the stage timings of
``measure/bench_alfred_dag.py --json``, and writes every row per split (val = valid_seen,
test = valid_unseen when the release has it) with Exec / LCS / Corr / Goal as fractions, the
planner's failing val plans by cause, the git revision and a hash of the params the run used
(``<data>/params.yaml``, written by the bench script). Usage:

    python measure/alfred_results.py --data runs/alfred --timings runs/alfred_times.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
ROWS = {"retrieval": "Retrieval (nearest training goal sentence, MiniLM)",
        "planner": "GaLa tiny planner, greedy", "planner_verified":
        "GaLa tiny planner, best of N by executor on the perceived scene"}
# The paper's ALFRED column (Exec % / LCS / Corr %), quoted, not reproduced.
PAPER = {"GaLa (paper)": (89.9, 0.67, 50.1), "LLaPa (paper)": (85.3, 0.62, 48.6),
         "InternVL3-8B (paper)": (81.9, 0.58, 45.5), "GPT-4o (paper)": (90.4, 0.60, 47.4)}


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                          check=True).stdout.strip()


def _cell(block: dict) -> dict:
    a = block["all"]
    return {k: a[k] for k in ("exec", "lcs", "corr", "goal", "n")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--timings", default=None)
    ap.add_argument("--out", default=str(REPO / "results" / "alfred_planner.json"))
    args = ap.parse_args()
    data = Path(args.data)
    planner = json.loads((data / "eval" / "planner.json").read_text())
    shipped = json.loads((data / "eval" / "metrics.json").read_text())
    params_text = (data / "params.yaml").read_text()
    params = yaml.safe_load(params_text)
    rows: dict = {}
    for key, title in ROWS.items():
        if key not in planner:
            continue
        rows[key] = {"title": title, "splits": {split: _cell(m) for split, m in planner[key].items()},
                     "failure_causes": {split: m.get("failure_causes", {})
                                        for split, m in planner[key].items()}}
    if "gold" in shipped:
        rows["gold"] = {"title": "Expert plan (high_pddl)",
                        "splits": {split: _cell(m) for split, m in shipped["gold"]["splits"].items()
                                   if split != "train"}}
    result = {
        "benchmark": "alfred",
        "revision": _git("rev-parse", "HEAD"),
        "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
        "params_sha256": hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest(),
        "params": {"dataset": params["dataset"], "finetune_epochs": params["finetune"]["epochs"],
                   "tricl_epochs": params["tricl"]["epochs"], "sft_knowledge":
                   params["sft"]["knowledge"], "num_candidates":
                   params["planner"]["num_candidates"]},
        "splits": {"val": "valid_seen", "test": "valid_unseen"},
        "units": "exec, lcs, corr, goal as fractions; on ALFRED corr = goal (task type's goal)",
        "rows": rows,
        "paper_rows_quoted": {k: dict(zip(("exec_pct", "lcs", "corr_pct"), v))
                              for k, v in PAPER.items()},
    }
    metrics_dir = data / "metrics"
    if (metrics_dir / "area_label.json").exists():  # accuracy against the FloorPlan's room
        area = json.loads((metrics_dir / "area_label.json").read_text())
        result["area_label"] = {k: area[k] for k in ("train", "val", "test", "train_cv")
                                if k in area}
    if (metrics_dir / "tricl.json").exists():  # room probe, TriCL vs text embeddings
        probe = json.loads((metrics_dir / "tricl.json").read_text()).get("probe") or {}
        if any(v.get("tricl") is not None for v in probe.values()):
            result["tricl_probe"] = probe
    if args.timings:
        result["timings"] = json.loads(Path(args.timings).read_text())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    lines = [f"ALFRED (`{out.name}`, revision {result['revision'][:10]}, params "
             f"{result['params_sha256'][:10]}); Exec %, LCS, Corr % (= Goal)", "",
             "| Method | split | n | Exec | LCS | Corr |", "|---|---|---:|---:|---:|---:|"]
    for row in rows.values():
        for split, c in sorted(row["splits"].items()):
            lines.append(f"| {row['title']} | {split} | {c['n']} | {100 * c['exec']:.1f} | "
                         f"{c['lcs']:.3f} | {100 * c['corr']:.1f} |")
    for name, (e, lcs, corr) in PAPER.items():
        lines.append(f"| {name}, quoted | – | – | {e} | {lcs} | {corr} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
