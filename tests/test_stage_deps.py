"""dvc.yaml's code deps of each stage are exactly the import closure of its entry point.

A stage whose ``deps`` miss a module it imports would not rerun when that module changes
(stale cache); a listed module it never imports reruns it for nothing. The closure follows
every ``import`` of a ``gala_core`` module, also those inside functions (lazy imports still
run), so this test fails as soon as an edit adds an import that dvc.yaml does not declare.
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


def _stages() -> dict[str, dict]:
    return yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


def _entry_script(stage: dict) -> Path:
    cmd = stage["cmd"].split()
    script = next(tok for tok in cmd if tok.startswith("stages/") and tok.endswith(".py"))
    return REPO / script


@pytest.mark.parametrize("name", sorted(_stages()))
def test_stage_code_deps_are_the_import_closure(name):
    stage = _stages()[name]
    entry = _entry_script(stage)
    closure = import_closure(entry)
    declared = _declared_code(stage.get("deps", []))
    missing = sorted(closure - declared)
    unused = sorted(declared - closure)
    assert not missing, f"dvc.yaml stage {name!r} imports but does not depend on {missing}"
    assert not unused, f"dvc.yaml stage {name!r} depends on code it never imports: {unused}"
    for dep in stage.get("deps", []):
        if dep.startswith(("gala_core", "stages")):
            assert (REPO / dep).exists(), f"dvc.yaml stage {name!r}: dep {dep} does not exist"


def test_closure_follows_lazy_imports(tmp_path):
    """The rule the test relies on: an import inside a function counts."""
    closure = import_closure(REPO / "stages" / "evaluate.py")
    assert "gala_core/evaluation/simulator.py" in closure  # imported inside a function only
    assert "gala_core/cli.py" not in closure
