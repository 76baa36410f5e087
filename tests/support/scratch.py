"""Scratch projects at test sizes, for the end-to-end tests."""

from __future__ import annotations

from pathlib import Path

from gala_core.scratch import edit_yaml


def use_test_sizes(dest: Path) -> None:
    """Steps 2 and 3 at test sizes in the copy's ``conf/`` (a 2-epoch, 32-wide TriCL, a
    1-epoch, 32-wide tiny planner, 2 sampled candidates), so that every ``dvc exp run``, which
    recomposes ``conf/``, keeps them; recompose ``params.yaml`` and commit afterwards."""
    def tiny(cfg):
        cfg.update(epochs=1, save_every_steps=0)
        cfg["tiny"].update(d_model=32, heads=2, encoder_layers=1, decoder_layers=1,
                           text_encoder="hashed")

    def tricl(cfg):
        cfg.update(epochs=2, hidden_dim=32, proj_dim=32)
        cfg["probe"].update(C=[0.1], folds=2, max_iter=100)

    edit_yaml(dest / "conf/finetune/tiny.yaml", tiny)
    edit_yaml(dest / "conf/tricl/default.yaml", tricl)
    edit_yaml(dest / "conf/planner/default.yaml",
              lambda c: c.update(num_candidates=2, max_new_tokens=128))
