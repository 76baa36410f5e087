"""One validated way from a config section to a params dataclass (gala_core.config.params_from)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from gala_core.config import params_from
from gala_core.errors import ConfigError


@dataclass(frozen=True)
class Example:
    rate: float = 0.5
    steps: int = 3
    name: str = "a"
    flag: bool = False
    items: list[str] = field(default_factory=lambda: ["x"])
    anything: str | None = None


def test_values_defaults_and_int_for_float():
    p = params_from(Example, {"rate": 1, "steps": 7, "items": ["y", "z"]}, "ex")
    assert p == Example(rate=1.0, steps=7, items=["y", "z"])
    assert isinstance(p.rate, float)
    assert params_from(Example, None, "ex") == Example()


@pytest.mark.parametrize("cfg, message", [
    ({"step": 3}, "unknown parameter 'ex.step'"),
    ({"steps": 2.5}, "parameter 'ex.steps' must be int"),
    ({"steps": True}, "parameter 'ex.steps' must be int"),
    ({"flag": 1}, "parameter 'ex.flag' must be bool"),
    ({"name": 3}, "parameter 'ex.name' must be str"),
    ({"items": "y"}, "parameter 'ex.items' must be list"),
])
def test_bad_sections_name_the_key_and_the_file(cfg, message):
    with pytest.raises(ConfigError, match=message) as info:
        params_from(Example, cfg, "ex", path="conf/ex.yaml")
    assert "conf/ex.yaml" in str(info.value)


def test_not_a_mapping():
    with pytest.raises(ConfigError, match="parameter 'ex' must be a mapping"):
        params_from(Example, [1, 2], "ex")


def test_ignored_keys_belong_to_the_caller():
    assert params_from(Example, {"steps": 1, "nested": {}}, "ex", ignore=("nested",)).steps == 1


@pytest.mark.parametrize("build, where", [
    (lambda: __import__("gala_core.planning.tiny", fromlist=["x"]).TinyConfig.from_params(
        {"d_modle": 64}), "finetune.tiny.d_modle"),
    (lambda: __import__("gala_core.planning.train", fromlist=["x"]).TrainArgs.from_params(
        {"epoch": 3}), "finetune.epoch"),
    (lambda: __import__("gala_core.scene.layout", fromlist=["x"]).LayoutParams.from_dict(
        {"room_gapp": 1.0}), "detect.layout.room_gapp"),
    (lambda: __import__("gala_core.evaluation.simulator", fromlist=["x"]).sim_config_from(
        {"grounding_threshold": 0.6, "simulator": {"proximty": "any"}}),
     "evaluate.simulator.proximty"),
])
def test_misspelled_keys_are_errors_everywhere(build, where):
    with pytest.raises(ConfigError, match=f"unknown parameter '{where}'"):
        build()


# ------------------------------------------------------------------ one home per default
# Each params dataclass and the conf/ section it is built from. A field's value is written in
# one place: the section lists every parameter, and the dataclass restates none of them (only
# non-parameters, e.g. the text encoder's width that a model records, keep a default there).
def _sections():
    from gala_core.benchmarks.alfred.executor import AlfredConfig
    from gala_core.evaluation.simulator import SimConfig
    from gala_core.pipeline.fit_judge import JudgeFitParams, NegativeParams
    from gala_core.planning.internvl import InternVLOptions
    from gala_core.planning.tiny import TinyConfig
    from gala_core.planning.train import FINETUNE_STAGE_KEYS, TrainArgs
    from gala_core.scene.generative import GenerationParams
    from gala_core.scene.hypergraph import ClusterParams
    from gala_core.scene.layout import LayoutParams
    from gala_core.tricl.knowledge import KnowledgeParams
    from gala_core.tricl.texts import TextParams
    from gala_core.tricl.train import TRICL_SECTIONS, TrainParams
    from gala_core.tricl.views import ViewParams

    llm_keys = ("backend", "prompt", "retry_suffix", "free_text", "use_frames", "taxonomy",
                "areas", "anchors", "fit_split", "C")
    return [
        (SimConfig, "evaluate.simulator", (), ("grounding_threshold",), ()),
        (JudgeFitParams, "evaluate.judge_fit", (), ("negatives",), ()),
        (NegativeParams, "evaluate.judge_fit.negatives", (), (), ()),
        (InternVLOptions, "finetune.internvl", ("finetune=internvl",), (), ()),
        (TinyConfig, "finetune.tiny", (), (), ()),
        (TrainArgs, "finetune", (), (), FINETUNE_STAGE_KEYS),
        (GenerationParams, "area_label", ("area_label=llm",), (), llm_keys),
        (GenerationParams, "counterfactual", ("counterfactual=llm",), (), llm_keys),
        (ClusterParams, "cluster", (), ("eps",), ()),
        (LayoutParams, "detect.layout", (), (), ()),
        (AlfredConfig, "benchmarks.alfred.executor", ("benchmark=[alfred]",), (), ()),
        (KnowledgeParams, "tricl.knowledge", (), (), ()),
        (TextParams, "tricl.texts", (), (), ()),
        (ViewParams, "tricl.views", (), (), ()),
        (TrainParams, "tricl", (), ("views", "losses"), TRICL_SECTIONS + ("losses", "views")),
    ]


@pytest.mark.parametrize("cls, key, overrides, given, other_keys",
                         _sections(), ids=lambda v: v if isinstance(v, str) else None)
def test_each_parameter_value_is_written_once(cls, key, overrides, given, other_keys):
    """conf/ lists every parameter of the section; the dataclass restates no value."""
    import dataclasses

    from gala_core.params import conf_section

    section = conf_section(key, overrides)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    with_default = {n for n, f in fields.items() if f.default is not dataclasses.MISSING
                    or f.default_factory is not dataclasses.MISSING}
    assert not with_default & set(section), f"{cls.__name__} restates {with_default & set(section)}"
    needed = set(fields) - with_default - set(given)
    assert needed, cls  # the section has parameters to check
    missing = needed - set(section)
    assert not missing, f"conf/ section {key} lacks {sorted(missing)} of {cls.__name__}"
    assert set(section) <= set(fields) | set(other_keys), sorted(set(section) - set(fields))


def test_a_missing_parameter_is_an_error_naming_it():
    from gala_core.params import conf_section
    from gala_core.tricl.knowledge import KnowledgeParams

    cfg = conf_section("tricl.knowledge")
    del cfg["merge_cosine"]
    with pytest.raises(ConfigError, match="missing parameter 'tricl.knowledge.merge_cosine'"):
        KnowledgeParams.from_dict(cfg)


def test_an_override_a_benchmark_shadows_is_an_error_naming_the_key_to_set():
    """ActPlan-1K sets its own tricl.views feature masks: a shared override of one would change
    nothing (the benchmark's value wins), so composing refuses it and names the key that works;
    a shared key the benchmark leaves alone, and the benchmark's own key, still compose."""
    from gala_core.params import REPO_CONF, benchmark_params

    with pytest.raises(ConfigError, match=r"set benchmarks\.actplan1k\.tricl\.views\."
                                          r"node_feature_mask instead") as err:
        benchmark_params("actplan1k", ["tricl.views.node_feature_mask=0.4"], REPO_CONF)
    assert err.value.path == "conf/benchmark/actplan1k.yaml"
    shared = benchmark_params("actplan1k", ["tricl.views.incidence_mask=0.4"], REPO_CONF)
    assert shared["tricl"]["views"]["incidence_mask"] == 0.4
    own = benchmark_params("actplan1k", ["benchmarks.actplan1k.tricl.views.node_feature_mask=0.4"],
                           REPO_CONF)
    assert own["tricl"]["views"]["node_feature_mask"] == 0.4


def test_the_alfred_schedule_scripts_default_candidates_compose_to_what_they_name():
    """measure/alfred_finetune_schedule.py's candidates must pass compose's refusal of shared
    keys ALFRED sets itself, and Hydra's of keys ALFRED's own section lacks."""
    from gala_core.params import benchmark_params

    script = _measure_script("alfred_finetune_schedule")

    composed = {}
    for text in script.DEFAULT_CANDIDATES:
        name, overrides = script.parse_candidate(text)
        ft = benchmark_params("alfred", [f"{script.OWN}.num_threads=1", *overrides])["finetune"]
        composed[name] = (ft["epochs"], ft["tiny"]["dropout"], ft["tiny"]["ffn_mult"],
                          ft["tiny"]["d_model"], ft["tiny"]["encoder_layers"], ft["num_threads"])
    assert composed == {"today": (15, 0.0, 2, 128, 2, 1), "drop4x": (15, 0.1, 4, 128, 2, 1),
                        "epochs12": (12, 0.0, 2, 128, 2, 1), "d96": (15, 0.0, 2, 96, 2, 1),
                        "enc1": (15, 0.0, 2, 128, 1, 1)}


def test_the_alfred_schedule_rule_reads_the_mean_over_seeds_and_reuses_runs_by_seed(tmp_path):
    """A candidate's figures are the means of its seeds' runs, so a seed that flatters the
    reference cannot decide alone; an earlier run is reused by its overrides and seed (no seed
    override is seed 0), never by name."""
    import json

    script = _measure_script("alfred_finetune_schedule")
    assert script.seed_key(["a=1", "finetune.seed=2"]) == (("a=1",), 2)
    assert script.seed_key(["a=1"]) == (("a=1",), 0)

    def run(overrides, corr, lcs, per_step):
        return {"overrides": overrides, "oof": {"exec": 0.99, "lcs": lcs, "corr": corr},
                "cost": {"full_train_steps": 585 if not overrides or "e13" not in overrides[0]
                         else 507, "train_cpu_s_per_step": per_step}, "folds": []}

    today = script.over_seeds([], {0: run([], 0.531, 0.683, 0.4),
                                   1: run(["finetune.seed=1"], 0.497, 0.672, 0.4)})
    e13 = script.over_seeds(["e13=1"], {0: run(["e13=1"], 0.527, 0.682, 0.4),
                                        1: run(["e13=1", "finetune.seed=1"], 0.545, 0.687, 0.4)})
    assert today["oof"] == {"exec": 0.99, "lcs": 0.6775, "corr": 0.514}
    assert e13["cost"]["full_train_cpu_s"] == 202.8
    # seed 0 alone keeps the reference (LCS 0.682 < 0.683); the means pick the cheaper one
    assert script.choose({"today": today, "e13": e13}, 1.0) == "e13"
    assert script.choose({"today": {**today, "oof": today["seeds"]["0"]["oof"]},
                          "e13": {**e13, "oof": e13["seeds"]["0"]["oof"]}}, 1.0) == "today"
    # an LCS slack set beforehand lets a candidate 0.0007 under through, not one 0.006 under
    seed0 = {"today": {**today, "oof": today["seeds"]["0"]["oof"]},
             "e13": {**e13, "oof": e13["seeds"]["0"]["oof"]}}
    assert script.choose(seed0, 1.0, lcs_tolerance=0.005) == "e13"
    seed0["e13"]["oof"] = {**seed0["e13"]["oof"], "lcs": 0.677}
    assert script.choose(seed0, 1.0, lcs_tolerance=0.005) == "today"

    earlier = tmp_path / "earlier.json"
    earlier.write_text(json.dumps({"records": 10, "folds": 2, "git_revision": "abc",
                                   "candidates": {"whatever": run(["e13=1"], 0.5, 0.6, 0.3),
                                                  "both": e13}}))
    reused = script.reusable([str(earlier)], [{}] * 10, 2)
    assert set(reused) == {(("e13=1",), 0), (("e13=1",), 1)}
    assert reused[(("e13=1",), 1)]["oof"]["corr"] == 0.545
    assert reused[(("e13=1",), 0)]["git_revision"] == "abc"


def _measure_script(name: str):
    import importlib.util
    import sys
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        f"measure_{name}", Path(__file__).resolve().parents[1] / "measure" / f"{name}.py")
    script = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = script  # dataclasses resolve their module's annotations there
    spec.loader.exec_module(script)
    return script


def test_the_planner_choice_candidates_compose_to_what_they_name():
    """measure/planner_choice.py's candidates set the key each names on ActPlan-1K."""
    from gala_core.params import benchmark_params

    script = _measure_script("planner_choice")
    got = {}
    for choice, spec in script.CHOICES.items():
        for name, overrides in spec.candidates.items():
            ft = benchmark_params("actplan1k", overrides)["finetune"]
            got[(choice, name)] = (ft["tiny"]["tricl_norm"], ft["joint"]["enabled"])
    assert got == {("tricl_norm", "none"): ("none", False),
                   ("tricl_norm", "standardise"): ("standardise", False),
                   ("tricl_norm", "layernorm"): ("layernorm", False),
                   ("joint", "separate"): ("none", False), ("joint", "joint"): ("none", True)}


def test_planner_choice_asks_joint_for_a_gain_its_interval_does_not_cross_zero():
    script = _measure_script("planner_choice")

    def figures(low, diff, joint_exec):
        return {"separate": {"mean": {"exec": 80.0, "lcs": 0.2}},
                "joint": {"mean": {"exec": joint_exec, "lcs": 0.2},
                          "vs_separate": {"exec": {"diff": diff, "low": low, "high": diff + 1}}}}

    # a higher mean whose interval crosses 0 keeps the cheaper separate encoder
    assert script.choose("joint", ["separate", "joint"], figures(-0.5, 1.0, 81.0))[1] == \
        "separate"
    assert script.choose("joint", ["separate", "joint"], figures(0.2, 1.0, 81.0))[1] == "joint"
    # tricl_norm: the highest mean Exec; a tie keeps the earlier candidate
    norm = {"none": {"mean": {"exec": 79.0, "lcs": 0.2}},
            "layernorm": {"mean": {"exec": 79.0, "lcs": 0.2}},
            "standardise": {"mean": {"exec": 79.0, "lcs": 0.3}}}
    assert script.choose("tricl_norm", ["none", "layernorm", "standardise"], norm)[1] == \
        "standardise"
    del norm["standardise"]
    assert script.choose("tricl_norm", ["none", "layernorm"], norm)[1] == "none"
