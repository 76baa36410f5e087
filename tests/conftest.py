"""Shared fixtures: the real ActPlan-1K and ALFRED copies, the shared scratch DVC project, the
launch environment; the test tiers. Support code is in tests/support/.

Tiers (markers, applied here where a fixture implies them):
- ``e2e``: DVC projects in temporary repos (a test that uses ``demo_project`` or
  ``demo_template``, or a module that builds its own);
- ``multiproc``: launched process groups (``launch_env``: ``accelerate launch``, two 'nodes');
- ``slow``: a heavy in-process test, marked where it is written.
The fast loop is ``python -m pytest -m "not e2e and not multiproc and not slow"``; the README's
``python -m pytest`` runs everything.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from tests.support.launch import cpu_launch_env
from tests.support.paths import actplan_root_path, alfred_root_path, missing_data

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("YOLO_OFFLINE", "true")
# One intra-op thread per process (set before torch is imported, inherited by the DVC projects'
# stages): xdist runs a worker per core plus one, and a torch op on 2 OpenMP threads beside
# other busy processes spin-waits (measured: a 6 s planner test took 255 s at load 5). Code
# that asks for a thread count (finetune.num_threads, the embedder's 1) still gets it.
os.environ["OMP_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"
# The on-disk caches (finetune's features, the embedder's vector store): a folder of this test
# session's own, never the user's ~/.cache, so that what a test reads was computed in this
# session. One folder for the whole session: xdist's workers inherit the controller's
# environment, so the DVC projects of both workers share the vectors they embed (a cache hit
# is byte-identical to a miss: tests/test_embeddings.py, and every forced rerun checks it).
if "GALA_TEST_SESSION_CACHE" not in os.environ:
    os.environ["GALA_TEST_SESSION_CACHE"] = tempfile.mkdtemp(prefix="gala-test-cache-")
os.environ["GALA_CACHE_DIR"] = os.environ["GALA_TEST_SESSION_CACHE"]

E2E_FIXTURES = frozenset({"demo_template", "demo_project", "e2e_project"})
MULTIPROC_FIXTURES = frozenset({"launch_env"})


# Under pytest-xdist (``-n auto --dist loadgroup`` in pyproject), the work a worker takes at a time:
# everything on the session's reproduced demo project together (it is built once), every launched
# process group together (they bind ports), and otherwise a module (its module-scoped projects
# are built once). The heaviest groups are handed out first, so that no worker starts one last.
HEAVY_FIRST = ("demo_template", "tests.test_pipeline_e2e", "launch")
# Modules that score what the two-benchmark project's stages score (every shipped ActPlan-1K
# plan): they join its group and run after it, on its worker, reading the vectors its stages
# left in the session's store (test_judge's scoring: 95 s cold, ~27 s warm).
AFTER_E2E = ("tests.test_judge",)


def _group(item, names: set[str]) -> str:
    if names & {"demo_template", "demo_project"}:
        return "demo_template"
    if names & MULTIPROC_FIXTURES:
        return "launch"
    if item.module.__name__ in AFTER_E2E:
        return "tests.test_pipeline_e2e"
    return item.module.__name__


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core, plus one. The heavy tests are DVC projects whose stages
    wait on process start-up, git and file hashing: with one worker per core, CI's 2 cores were
    ~78 % busy during the tests (24 CPU-min in 15.3 min); a third worker fills those waits.
    ``PYTEST_XDIST_AUTO_NUM_WORKERS`` (xdist's own setting) still decides when it is set."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    return (os.cpu_count() or 1) + 1


def pytest_collection_modifyitems(config, items):
    groups = {}
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        if names & E2E_FIXTURES:
            item.add_marker(pytest.mark.e2e)
        if names & MULTIPROC_FIXTURES:
            item.add_marker(pytest.mark.multiproc)
        groups[item.nodeid] = _group(item, names)
        item.add_marker(pytest.mark.xdist_group(groups[item.nodeid]))
    rank = {g: k for k, g in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: (rank.get(groups[item.nodeid], len(rank)),
                                 item.module.__name__ in AFTER_E2E))  # stable otherwise


@pytest.fixture(scope="session")
def actplan_root() -> Path:
    root = actplan_root_path()
    if not (root / "bleu-cls").is_dir() and not (root / "annotation").is_dir():
        missing_data(f"ActPlan-1K data not found at {root} (set ACTPLAN1K_ROOT)")
    return root


@pytest.fixture(scope="session")
def alfred_root() -> Path:
    root = alfred_root_path()
    if not (root / "json_2.1.0").is_dir():
        missing_data(f"ALFRED data not found at {root} (set ALFRED_ROOT)")
    return root


@pytest.fixture(scope="session")
def demo_template(tmp_path_factory) -> tuple[Path, dict[str, str], str]:
    """The generated-households scratch project at test sizes, reproduced once per session:
    (folder, environment, ``dvc repro``'s output). Read it; copy it to change it."""
    from tests.support.scratch import build_demo_template

    dest = tmp_path_factory.mktemp("demo_template") / "project"
    env, out = build_demo_template(dest)
    return dest, env, out


@pytest.fixture(scope="module")
def demo_project(demo_template, tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A copy of ``demo_template`` for one test module to edit and rerun."""
    from tests.support.scratch import copy_project

    dest = tmp_path_factory.mktemp("demo_project") / "project"
    return dest, copy_project(demo_template[0], dest)


@pytest.fixture
def launch_env():
    """``launch_env(**extra)``: the environment of a launched CPU process group."""
    return cpu_launch_env
