"""Compose ``conf/`` (Hydra config groups) into ``params.yaml``.

``params.yaml`` is what ``dvc repro`` tracks and what the stages read; ``conf/`` is where
defaults and alternatives live. Edit ``params.yaml`` for a one-off change, or change ``conf/``
and regenerate with ``python -m gala_core.params`` (``--check`` verifies they agree);
``dvc exp run -S detect=ultralytics`` composes ``conf/`` the same way for one experiment.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

HEADER = ("# Composed from conf/ by `python -m gala_core.params` (Hydra). Stages read this file;\n"
          "# edit it directly for a one-off change, or edit conf/ and regenerate.\n")


def compose(conf_dir: str | Path = "conf", overrides: Sequence[str] = ()) -> dict:
    """``conf/`` composed with the Hydra ``overrides``.

    Raises:
        ConfigError: an override of a shared ``tricl`` / ``finetune`` key that an enabled
            benchmark sets itself (``benchmarks.<name>.tricl...``): the benchmark's value wins
            (:func:`gala_core.config.select_benchmark`), so the override would change nothing.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(Path(conf_dir).resolve()), version_base="1.3"):
        cfg = hydra_compose(config_name="config", overrides=list(overrides))
    composed = OmegaConf.to_container(cfg, resolve=True)
    _refuse_shadowed(composed, overrides)
    return composed


def _refuse_shadowed(composed: dict, overrides: Sequence[str]) -> None:
    from gala_core.config import BENCHMARK_OVERRIDES
    from gala_core.errors import ConfigError

    for override in overrides:
        key = override.lstrip("+~").split("=", 1)[0]
        parts = key.split(".")
        # one part is a config group's choice (finetune=internvl), not a value
        if parts[0] not in BENCHMARK_OVERRIDES or len(parts) < 2:
            continue
        for name, own in (composed.get("benchmarks") or {}).items():
            node = own
            for part in parts:
                if not isinstance(node, dict) or part not in node:
                    break
                node = node[part]
            else:
                raise ConfigError(
                    f"override {key!r}: benchmark {name} sets its own {key} "
                    f"(conf/benchmark/{name}.yaml), which wins over the shared value, so this "
                    f"override would change nothing; set benchmarks.{name}.{key} instead",
                    path=f"conf/benchmark/{name}.yaml")


REPO_CONF = Path(__file__).resolve().parents[1] / "conf"


def conf_section(key: str, overrides: Sequence[str] = (), conf_dir: str | Path = REPO_CONF
                 ) -> dict:
    """Section ``key`` (dotted, e.g. ``"evaluate.simulator"``) of ``conf/`` composed with
    ``overrides``: the values a stage gets by default, for code that builds a params dataclass
    outside a stage (scripts, tests), so that no value is restated beside ``conf/``."""
    import copy

    from gala_core.config import section

    return copy.deepcopy(section(_composed(str(conf_dir), tuple(overrides)), key))


@functools.lru_cache(maxsize=8)
def _composed(conf_dir: str, overrides: tuple[str, ...]) -> dict:
    return compose(conf_dir, overrides)


def benchmark_params(name: str, overrides: Sequence[str] = (),
                     conf_dir: str | Path = REPO_CONF) -> dict:
    """``conf/`` composed with benchmark ``name`` alone enabled, as its stages see it
    (``dataset`` = its section): what a script runs stage functions with outside DVC."""
    from gala_core.config import select_benchmark

    return select_benchmark(compose(conf_dir, [f"benchmark=[{name}]", *overrides]), name)


def write_params(composed: dict, out: str | Path = "params.yaml") -> None:
    """``params.yaml`` as the stages read it: the header, then the composed config in order."""
    Path(out).write_text(HEADER + yaml.safe_dump(composed, sort_keys=False))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. detect=ultralytics")
    ap.add_argument("--conf", default="conf")
    ap.add_argument("--out", default="params.yaml")
    ap.add_argument("--check", action="store_true", help="fail if --out differs from conf/")
    args = ap.parse_args(argv)
    composed = compose(args.conf, args.overrides)
    out = Path(args.out)
    if args.check:
        current = yaml.safe_load(out.read_text()) if out.exists() else None
        if current != composed:
            print(f"{out} differs from the composition of {args.conf}/; regenerate with "
                  "`python -m gala_core.params`", file=sys.stderr)
            return 1
        print(f"{out} matches {args.conf}/")
        return 0
    write_params(composed, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
