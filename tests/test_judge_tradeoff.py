"""measure/judge_tradeoff.py's sweep on constructed rows: the veto caps the second gold
style's acceptance, and the figures at each threshold are the verdicts' own."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_SPEC = importlib.util.spec_from_file_location(
    "judge_tradeoff", Path(__file__).resolve().parents[1] / "measure" / "judge_tradeoff.py")
tradeoff = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(tradeoff)

# neither the reference rule (Exec < 0.95) nor, unless asked, the veto applies
PLAIN = {"exec": 0.5, "ref_achieved_none": 0.0, "achieved_recall": 0.0, "rel_progress": 0.0,
         "ref_places": 0.0, "placement_recall": 1.0}
VETOED = {**PLAIN, "ref_places": 1.0, "placement_recall": 0.0}


def rows():
    lab = [{**PLAIN, "label": lbl, "source": src, "activity": f"a{i}"}
           for i, (lbl, src) in enumerate([(True, "gpt4v"), (False, "gpt4v"),
                                           (True, "gemini"), (False, "gemini")])]
    gold = [{**(VETOED if i == 0 else PLAIN), "source": "gold_2_vs_1", "activity": f"a{i}"}
            for i in range(4)]
    negs = [{**PLAIN, "kind": k, "activity": "a0"} for k in tradeoff.MUTATIONS]
    return {"labelled": lab, "gold": gold, "negatives": negs}


def probs():
    return {"lab": np.array([0.9, 0.2, 0.8, 0.3]), "gold": np.array([0.9, 0.9, 0.9, 0.6]),
            "neg": np.array([0.1, 0.1, 0.1, 0.1, 0.7])}


def test_the_veto_caps_the_second_style_and_the_figures_are_the_verdicts():
    r, p = rows(), probs()
    with_veto = {pt["threshold"]: pt for pt in tradeoff.sweep(r, p, veto=True)}
    without = {pt["threshold"]: pt for pt in tradeoff.sweep(r, p, veto=False)}
    # at 0.5: labels split perfectly; 3 of 4 style-2 plans accepted, 2 with the first vetoed
    assert with_veto[0.5]["mcc"] == 1.0 and with_veto[0.5]["max_rate_gap"] == 0.0
    assert without[0.5]["second_style_judged_correct"] == 1.0
    assert with_veto[0.5]["second_style_judged_correct"] == 0.75
    # the last mutation (p 0.7) is accepted at 0.5 and rejected above 0.7
    assert with_veto[0.5]["mutation_rejected"]["no_opening"] == 0.0
    assert with_veto[0.75]["mutation_rejected"]["no_opening"] == 1.0
    assert with_veto[0.5]["mutation_rejected"]["cut_short"] == 1.0
    s = tradeoff.summarise(list(with_veto.values()), max_gap=0.05)
    assert s["max_second_style"] == 0.75 and s["at_target"] is None
    t = tradeoff.summarise(list(without.values()), max_gap=0.05)
    assert t["at_target"]["second_style_judged_correct"] >= tradeoff.STYLE_TARGET
    assert t["at_target"]["mcc"] == 1.0 and t["best"]["mcc"] == 1.0
