"""Reading ``params.yaml`` (composed from ``conf/`` by Hydra) with clear errors.

Stages read the committed ``params.yaml`` (what ``dvc repro`` tracks); ``conf/`` holds the
Hydra config groups it is composed from (``dvc exp run -S detect=ultralytics``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from gala_core.errors import ConfigError

PARAMS_FILE = "params.yaml"


def load_params(path: str | Path = PARAMS_FILE) -> dict[str, Any]:
    path = Path(path)
    if not path.exists():
        raise ConfigError("params file not found (run from the repository root)", path=path)
    try:
        params = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"invalid YAML: {exc}", path=path) from None
    if not isinstance(params, dict):
        raise ConfigError("top level must be a mapping", path=path)
    return params


def section(params: dict[str, Any], key: str) -> dict[str, Any]:
    """``params[key]`` as a dict, or a ConfigError naming the missing key."""
    value: Any = params
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            raise ConfigError(f"missing parameter '{key}'", path=PARAMS_FILE)
        value = value[part]
    if not isinstance(value, dict):
        raise ConfigError(f"parameter '{key}' must be a mapping", path=PARAMS_FILE)
    return value


def require(cfg: dict[str, Any], key: str, type_: type | tuple[type, ...], where: str) -> Any:
    if key not in cfg:
        raise ConfigError(f"missing parameter '{where}.{key}'", path=PARAMS_FILE)
    value = cfg[key]
    if type_ is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, type_) or (isinstance(value, bool) and type_ in (int, float)):
        names = type_.__name__ if isinstance(type_, type) else "/".join(t.__name__ for t in type_)
        raise ConfigError(f"parameter '{where}.{key}' must be {names}, got {value!r}",
                          path=PARAMS_FILE)
    return value
