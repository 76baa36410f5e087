"""Scratch DVC projects at test sizes for the end-to-end tests, reproduced once per session.

``demo_template`` is the generated-households project reproduced by ``dvc repro`` (the
repository's default DAG at test sizes); tests get a copy of it (``copy_project``), so that
each can edit params and rerun stages without reproducing from nothing.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from gala_core.scratch import edit_yaml, make_scratch_project, project_env, run

#: generated households in the shared project: 12 normal / counterfactual pairs
DEMO_N = 24


def use_test_sizes(dest: Path) -> None:
    """Steps 2 and 3 at test sizes in the copy's ``conf/`` (a 2-epoch, 32-wide TriCL, a
    1-epoch, 32-wide tiny planner, 2 sampled candidates, 2 pictures), so that every ``dvc exp run``, which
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
    edit_yaml(dest / "conf/render/default.yaml", lambda c: c.update(max_samples=2))


def build_demo_template(dest: Path) -> tuple[dict[str, str], str]:
    """The generated-households project at test sizes (``DEMO_N`` instances, 2 pictures), its
    conf/ committed and the DAG reproduced and committed: (environment, ``dvc repro``'s output).
    """
    env = make_scratch_project(dest)
    use_test_sizes(dest)
    edit_yaml(dest / "conf/demo_data/default.yaml", lambda c: c.update(n=DEMO_N))
    run([sys.executable, "-m", "gala_core.params"], dest, env)
    run(["git", "add", "-A"], dest, env)
    run(["git", "commit", "-qm", "test sizes"], dest, env)
    out = run([sys.executable, "-m", "dvc", "repro"], dest, env).stdout
    run(["git", "add", "-A"], dest, env)
    run(["git", "commit", "-qm", "reproduced"], dest, env)
    return env, out


def copy_project(src: Path, dest: Path) -> dict[str, str]:
    """A copy of a scratch project (git history, DVC cache and outputs); its environment."""
    shutil.copytree(src, dest, symlinks=True)
    return project_env(dest)
