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


def load_params(path: str | Path = PARAMS_FILE, benchmark: str | None = None) -> dict[str, Any]:
    """``params.yaml`` as a dict. With ``benchmark`` (a per-benchmark stage, ``prepare@alfred``),
    its ``dataset`` key is that benchmark's section ``benchmarks.<name>`` plus ``name``: the one
    benchmark the stage runs on."""
    params = _read_params(Path(path))
    return params if benchmark is None else select_benchmark(params, benchmark, path)


# Shared sections a benchmark may give its own values of (``benchmarks.<name>.tricl: {epochs:
# 2}``): its stages read the shared section with those keys replaced.
BENCHMARK_OVERRIDES = ("tricl", "finetune")


def select_benchmark(params: dict[str, Any], benchmark: str,
                     path: str | Path = PARAMS_FILE) -> dict[str, Any]:
    """``params`` with ``dataset`` set to the enabled benchmark ``benchmarks.<benchmark>``, and
    the shared sections of :data:`BENCHMARK_OVERRIDES` updated by the benchmark's own values."""
    enabled = params.get("benchmarks")
    if not isinstance(enabled, dict) or benchmark not in enabled:
        raise ConfigError(f"benchmark {benchmark!r} is not enabled in 'benchmarks' (enabled: "
                          f"{', '.join(enabled or {}) or 'none'}); enable it with "
                          f"`dvc exp run -S 'benchmark=[{benchmark}]'`", path=path)
    if not isinstance(enabled[benchmark], dict):
        raise ConfigError(f"parameter 'benchmarks.{benchmark}' must be a mapping", path=path)
    own = enabled[benchmark]
    params = {**params, "dataset": {"name": benchmark, **own}}
    for name in BENCHMARK_OVERRIDES:
        values = own.get(name) or {}
        if not isinstance(values, dict):
            raise ConfigError(f"parameter 'benchmarks.{benchmark}.{name}' must be a mapping",
                              path=path)
        if values:
            params[name] = _merged(params.get(name) or {}, values, f"benchmarks.{benchmark}.{name}",
                                   path)
    return params


def _merged(base: dict[str, Any], values: dict[str, Any], where: str,
            path: str | Path) -> dict[str, Any]:
    """``base`` with ``values`` put in, nested mappings merged; a key ``base`` lacks is an error
    (an override of a setting that does not exist is a misspelling)."""
    check_keys(values, set(base), where, path)
    out = dict(base)
    for key, value in values.items():
        out[key] = (_merged(base[key], value, f"{where}.{key}", path)
                    if isinstance(value, dict) and isinstance(base[key], dict) else value)
    return out


def _read_params(path: Path) -> dict[str, Any]:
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


def check_keys(cfg: dict[str, Any], known: set[str] | tuple[str, ...], where: str,
               path: str | Path = PARAMS_FILE) -> None:
    """A ConfigError naming the first key of ``cfg`` that is not in ``known`` (and the file)."""
    unknown = sorted(set(cfg) - set(known))
    if unknown:
        raise ConfigError(f"unknown parameter '{where}.{unknown[0]}' (known: "
                          f"{', '.join(sorted(known))})", path=path)


def _type_name(hint: Any) -> str:
    import typing

    if hint is float:
        return "a number"
    origin = typing.get_origin(hint)
    if origin in (list, tuple):
        return "list"
    return getattr(origin or hint, "__name__", str(hint))


def _coerce(value: Any, hint: Any, key: str, path: str | Path) -> Any:
    """``value`` checked against the field's type ``hint`` (int accepted for float; a list for
    a tuple; ``X | None`` accepts None)."""
    import types
    import typing

    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        hint = next(h for h in options if h is not type(None))
        origin = typing.get_origin(hint)
    if hint is Any:
        return value
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif origin in (list, tuple):
        if isinstance(value, (list, tuple)):
            return origin(value)
    elif isinstance(origin or hint, type) and isinstance(value, origin or hint):
        return value
    raise ConfigError(f"parameter '{key}' must be {_type_name(hint)}, got {value!r}",
                      path=path)


def params_from(cls: type, cfg: dict[str, Any] | None, where: str,
                path: str | Path = PARAMS_FILE, ignore: tuple[str, ...] = (),
                given: dict[str, Any] | None = None) -> Any:
    """The params dataclass ``cls`` built from the config section ``where`` of ``path``.

    The one way a config section becomes parameters. ``conf/`` is the one home of every
    parameter's value, so a field has no default there: a key the section lacks is an error
    naming it, and so is an unknown key (a misspelled key must never silently fall back to a
    value written somewhere else). Only fields that are not parameters (constants a model
    records, e.g. the text encoder's width) keep a default, and ``conf/`` never lists them
    (``tests/test_config.py`` checks both). Each value must have its field's type (an int is
    accepted for a float, a list for a tuple).

    Args:
        cls: a dataclass.
        cfg: the section (``None`` is an empty section).
        where: the section's dotted name, e.g. ``"finetune.tiny"``, used in messages.
        path: the file the section comes from, used in messages.
        ignore: keys of ``cfg`` that are not fields of ``cls`` (a nested section, or a key the
            calling stage reads itself).
        given: values of fields the caller built itself (e.g. a nested section's dataclass).
    """
    import dataclasses
    import typing

    if cfg is None:
        cfg = {}
    if not isinstance(cfg, dict):
        raise ConfigError(f"parameter '{where}' must be a mapping, got {cfg!r}", path=path)
    given = given or {}
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    check_keys(cfg, (set(fields) - set(given)) | set(ignore), where, path)
    hints = typing.get_type_hints(cls)
    values = dict(given)
    for name, f in fields.items():
        if name in given:
            continue
        if name in cfg:
            values[name] = _coerce(cfg[name], hints[name], f"{where}.{name}", path)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"missing parameter '{where}.{name}'", path=path)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"parameter '{where}': {exc}", path=path) from None
