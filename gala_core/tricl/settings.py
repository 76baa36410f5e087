"""The reading of the ``tricl`` params section that tricl-encode and joint training share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gala_core.config import require, section
from gala_core.errors import ConfigError

DEFAULT_TEXT_MODEL = "all-MiniLM-L6-v2"


@dataclass
class TriclParams:
    """The reading of the ``tricl`` section (tricl-encode, joint training)."""

    cfg: dict
    text: Any  # TextParams
    train: Any  # TrainParams
    knowledge: Any  # KnowledgeParams
    probe: dict
    train_splits: list[str]
    text_model: str | None
    planner_dim: int  # the planner's projections of w_i and d_j (tricl.planner_dim)
    planner_fit_rows: int  # at most this many rows in each projection's fit (0: no cap)

    def width(self, in_dim: int) -> int:
        """w_i's and d_j's width downstream: the encoder's, with its own text input beside it
        under ``tricl.text_residual``."""
        return self.train.hidden_dim + (in_dim if self.train.text_residual else 0)


def tricl_params(params: dict[str, Any]) -> TriclParams:
    from gala_core.tricl.knowledge import KnowledgeParams
    from gala_core.tricl.texts import TextParams
    from gala_core.tricl.train import TrainParams

    cfg = section(params, "tricl")
    probe_cfg = cfg.get("probe") or {}
    probe = {"C": require(probe_cfg, "C", list, "tricl.probe"),
             "folds": require(probe_cfg, "folds", int, "tricl.probe"),
             "max_iter": require(probe_cfg, "max_iter", int, "tricl.probe"),
             "max_fit_nodes": require(probe_cfg, "max_fit_nodes", int, "tricl.probe")}
    if probe["max_fit_nodes"] < 0:
        raise ConfigError("tricl.probe.max_fit_nodes must be >= 0 (0: no cap)",
                          path="params.yaml")
    train_splits = require(cfg, "train_splits", (list, str), "tricl")
    if isinstance(train_splits, str):
        train_splits = [train_splits]
    if not isinstance(train_splits, list) or not train_splits:
        raise ConfigError(f"tricl.train_splits must be a non-empty list of splits, got "
                          f"{train_splits!r}", path="params.yaml")
    planner_dim = require(cfg, "planner_dim", int, "tricl")
    fit_rows = require(cfg, "planner_fit_rows", int, "tricl")
    if planner_dim < 1 or fit_rows < 0:
        raise ConfigError(f"tricl.planner_dim must be >= 1 and tricl.planner_fit_rows >= 0 "
                          f"(0: no cap), got {planner_dim} and {fit_rows}", path="params.yaml")
    return TriclParams(cfg, TextParams.from_dict(cfg.get("texts") or {}),
                       TrainParams.from_dict(cfg),
                       KnowledgeParams.from_dict(cfg.get("knowledge") or {}), probe,
                       train_splits, cfg.get("text_model") or None, planner_dim, fit_rows)
