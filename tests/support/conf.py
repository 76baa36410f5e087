"""Params dataclasses as a stage builds them from ``conf/``, with a test's changes on top.

``conf/`` is the one home of every parameter's value (the dataclasses have no defaults), so a
test that needs "the default simulator, but two hands" asks for ``sim_config(hand_capacity=2)``.
"""

from __future__ import annotations

from dataclasses import replace

from gala_core.params import conf_section


def sim_config(**changes):
    from gala_core.evaluation.simulator import sim_config_from

    return replace(sim_config_from(conf_section("evaluate")), **changes)


def layout_params(**changes):
    from gala_core.scene.layout import LayoutParams

    return replace(LayoutParams.from_dict(conf_section("detect.layout")), **changes)


def cluster_params(eps: float, **changes):
    from gala_core.config import params_from
    from gala_core.scene.hypergraph import ClusterParams

    return params_from(ClusterParams, {**conf_section("cluster"), "eps": eps, **changes},
                       "cluster")


def tiny_config(**changes):
    from gala_core.planning.tiny import TinyConfig

    return replace(TinyConfig.from_params(conf_section("finetune.tiny")), **changes)


def train_args(**changes):
    from gala_core.planning.train import TrainArgs

    return replace(TrainArgs.from_params(conf_section("finetune")), **changes)


def internvl_options(**changes):
    from gala_core.planning.internvl import InternVLOptions

    return replace(InternVLOptions.from_params(conf_section("finetune.internvl",
                                                           ["finetune=internvl"])), **changes)


def alfred_config(**changes):
    from gala_core.benchmarks.alfred.executor import AlfredConfig

    return replace(AlfredConfig.from_dict(conf_section("benchmarks.alfred.executor",
                                                       ["benchmark=[alfred]"])), **changes)


def text_params(**changes):
    from gala_core.tricl.texts import TextParams

    return replace(TextParams.from_dict(conf_section("tricl.texts")), **changes)


def knowledge_params(**changes):
    from gala_core.tricl.knowledge import KnowledgeParams

    return replace(KnowledgeParams.from_dict(conf_section("tricl.knowledge")), **changes)


def generation_params(stage: str, **changes):
    """The ``llm`` backend's model settings of ``stage`` (area_label | counterfactual)."""
    from gala_core.scene.generative import GenerationParams

    section = conf_section(stage, [f"{stage}=llm"])
    fields = GenerationParams.__dataclass_fields__
    return replace(GenerationParams.from_dict({k: v for k, v in section.items() if k in fields},
                                              stage), **changes)


def evaluate_cfg(**changes) -> dict:
    """``conf/``'s ``evaluate`` section with ``changes`` (``simulator=`` merged key by key)."""
    cfg = conf_section("evaluate")
    cfg["simulator"].update(changes.pop("simulator", {}))
    return {**cfg, **changes}
