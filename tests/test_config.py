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
        {"simulator": {"proximty": "any"}}), "evaluate.simulator.proximty"),
])
def test_misspelled_keys_are_errors_everywhere(build, where):
    with pytest.raises(ConfigError, match=f"unknown parameter '{where}'"):
        build()
