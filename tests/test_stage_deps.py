"""dvc.yaml's code deps of each stage are exactly the import closure of its entry point.

A stage whose ``deps`` miss a module it imports would not rerun when that module changes
(stale cache); a listed module it never imports reruns it for nothing. The closure follows
every ``import`` of a ``gala_core`` module, also those inside functions (lazy imports still
run), so this test fails as soon as an edit adds an import that dvc.yaml does not declare.

A ``foreach`` stage (``prepare@alfred``) is checked for every benchmark the registry knows, not
only the enabled ones: the registry imports a benchmark's package by name
(``gala_core/benchmarks/<name>/``), which the stage declares as ``gala_core/benchmarks/${key}``.
Its template must cover each benchmark's closure (nothing missing for any), and every entry must
be used by some benchmark (the own package counts as used when any file of it runs).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]


def _module_file(module: str) -> Path | None:
    base = REPO.joinpath(*module.split("."))
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return None


def _imported_modules(path: Path) -> set[str]:
    """Every gala_core module ``path`` imports, its parent packages included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "gala_core"}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.split(".")[0] == "gala_core":
            found.add(node.module)
            # ``from gala_core.data import schema``: the name may be a submodule
            found |= {f"{node.module}.{a.name}" for a in node.names
                      if _module_file(f"{node.module}.{a.name}") is not None}
    with_parents = set()
    for module in found:
        parts = module.split(".")
        with_parents |= {".".join(parts[:k]) for k in range(1, len(parts) + 1)}
    return with_parents


def _is_docstring_only(path: Path) -> bool:
    body = ast.parse(path.read_text(encoding="utf-8")).body
    return all(isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant) for n in body)


def import_closure(entry: Path) -> set[str]:
    """Repo-relative files of every gala_core module ``entry`` runs (docstring-only
    package ``__init__`` files aside: nothing in them can change a result)."""
    seen: set[Path] = set()
    todo = [entry]
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for module in _imported_modules(path):
            file = _module_file(module)
            if file is not None and file not in seen:
                todo.append(file)
    return {str(p.relative_to(REPO)) for p in seen if not _is_docstring_only(p)}


def _declared_code(deps: list[str]) -> set[str]:
    """The .py files that a stage's deps cover (files, or every .py below a folder)."""
    out: set[str] = set()
    for dep in deps:
        path = REPO / dep
        if dep.endswith(".py"):
            out.add(dep)
        elif path.is_dir() and (dep.startswith("gala_core") or dep.startswith("stages")):
            out |= {str(p.relative_to(REPO)) for p in path.rglob("*.py")
                    if not _is_docstring_only(p)}
    return out


REGISTRY = "gala_core/benchmarks/registry.py"
BENCHMARK_DIR = "gala_core/benchmarks/${key}"


def _benchmarks() -> tuple[str, ...]:
    from gala_core.benchmarks.registry import BENCHMARKS

    return BENCHMARKS


def _stages() -> dict[str, dict]:
    return yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


def _entry_script(stage: dict) -> Path:
    body = stage.get("do", stage)
    cmd = body["cmd"].split()
    script = next(tok for tok in cmd if tok.startswith("stages/") and tok.endswith(".py"))
    return REPO / script


def _closure_for(entry: Path, key: str | None) -> set[str]:
    """The stage's closure when it runs on benchmark ``key`` (the registry imports its package)."""
    closure = import_closure(entry)
    if key is not None and REGISTRY in closure:
        closure |= import_closure(REPO / "gala_core" / "benchmarks" / key / "benchmark.py")
    return closure


@pytest.mark.parametrize("name", sorted(_stages()))
def test_stage_code_deps_are_the_import_closure(name):
    stage = _stages()[name]
    entry = _entry_script(stage)
    template = stage.get("do", stage).get("deps", [])
    keys = _benchmarks() if "foreach" in stage else (None,)
    used: set[str] = set()
    for key in keys:
        deps = [d.replace("${key}", key) for d in template] if key else template
        closure = _closure_for(entry, key)
        missing = sorted(closure - _declared_code(deps))
        assert not missing, (f"dvc.yaml stage {name!r} imports but does not depend on {missing}"
                             + (f" (benchmark {key})" if key else ""))
        used |= closure
        if key and BENCHMARK_DIR in template:
            used |= _declared_code([BENCHMARK_DIR.replace("${key}", key)])
    declared = set()
    for key in keys:
        declared |= _declared_code([d.replace("${key}", key) for d in template] if key
                                   else template)
    unused = sorted(declared - used)
    assert not unused, f"dvc.yaml stage {name!r} depends on code it never imports: {unused}"
    for dep in template:
        if dep.startswith(("gala_core", "stages")):
            for key in keys:
                path = dep.replace("${key}", key) if key else dep
                assert (REPO / path).exists(), f"dvc.yaml stage {name!r}: dep {path} does not exist"


def test_foreach_stages_cover_every_benchmark_package():
    """A stage that asks the registry must declare the benchmark's own package."""
    checked = 0
    for name, stage in _stages().items():
        if "foreach" not in stage:
            continue
        if REGISTRY in import_closure(_entry_script(stage)):
            assert BENCHMARK_DIR in stage["do"]["deps"], name
            checked += 1
    assert checked >= 3  # prepare, detect, evaluate at least


def test_closure_follows_lazy_imports(tmp_path):
    """The rule the test relies on: an import inside a function counts."""
    closure = import_closure(REPO / "stages" / "evaluate.py")
    assert "gala_core/evaluation/simulator.py" in closure  # imported inside a function only
    assert "gala_core/cli.py" not in closure


@pytest.mark.parametrize("package", ["planning", "tricl"])
def test_planning_and_tricl_import_nothing_from_pipeline(package):
    """planning/ and tricl/ are libraries the stages call: joint training reads TriCL's
    instances from planning, so neither may reach into a stage module (lazy imports count)."""
    files = sorted((REPO / "gala_core" / package).glob("*.py"))
    assert files
    for path in files:
        reached = sorted(f for f in import_closure(path) if f.startswith("gala_core/pipeline/"))
        assert not reached, f"{path.relative_to(REPO)} imports stage modules {reached}"


def test_pipeline_import_is_caught(tmp_path, monkeypatch):
    """The check above can fail: a module importing a stage module shows it in its closure."""
    closure = import_closure(REPO / "stages" / "tricl_encode.py")
    assert "gala_core/pipeline/tricl_encode.py" in closure
    assert "gala_core/tricl/instances.py" in closure
