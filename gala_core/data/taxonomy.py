"""The BEHAVIOR object taxonomy, read at run time from the installed ``bddl`` package.

``bddl`` (StanfordVL, a dependency) ships its synset hierarchy with each synset's abilities
(``generated_data/output_hierarchy_properties.json`` in bddl 3.6.0, which has no
``hierarchy_all.json``: ``openable``, ``toggleable``, ``slicer``, ``particleRemover``,
``waterSource``, ``heatSource``, ``coldSource``, ``fillable``, ...) and the object categories that model it (``fridge`` for
``electric_refrigerator.n.01``, ``burner`` for ``stove.n.01``). The simulator's affordances and
the grounder's aliases come from here, not from word lists typed into this repository: the
file is read from the installed package and never copied.

A synset the taxonomy lacks (a misspelt or custom one) gets no ability and no alias from it;
:func:`covers` tells the caller, which then falls back to its own lemma rule. A missing or
unreadable taxonomy file is a :class:`TaxonomyError` naming the path.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from gala_core.errors import GalaError

#: The file inside the installed ``bddl`` package (bddl 3.6.0).
TAXONOMY_FILE = "generated_data/output_hierarchy_properties.json"

#: Ability names (the taxonomy's own) the simulator reads, by what the simulator calls them
#: (a cleaning tool is :func:`is_cleaning_tool`).
ABILITIES = {
    "openable": "openable",
    "toggleable": "toggleable",
    "slicer": "slicer",
    "water_source": "waterSource",
    "heat_source": "heatSource",
    "cold_source": "coldSource",
}


class TaxonomyError(GalaError):
    """The bddl package's taxonomy is missing or unreadable."""


def taxonomy_path() -> Path:
    """Where the installed ``bddl`` package keeps its taxonomy (raises when it does not)."""
    try:
        import bddl
    except ImportError as exc:
        raise TaxonomyError(f"the bddl package is not installed ({exc}); the simulator reads "
                            "object abilities and aliases from its taxonomy "
                            f"({TAXONOMY_FILE})") from None
    path = Path(bddl.__file__).resolve().parent / TAXONOMY_FILE
    if not path.is_file():
        raise TaxonomyError(f"the installed bddl package has no taxonomy file {TAXONOMY_FILE} "
                            "(bddl 3.6.0 ships it); object abilities and aliases come from it",
                            path=path)
    return path


@lru_cache(maxsize=1)
def _load() -> dict[str, tuple[frozenset[str], tuple[str, ...], str | None]]:
    """synset -> (abilities, category names, parent synset)."""
    path = taxonomy_path()
    try:
        root = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TaxonomyError(f"unreadable taxonomy: {exc}", path=path) from None
    out: dict[str, tuple[frozenset[str], tuple[str, ...], str | None]] = {}
    stack: list[tuple[dict, str | None]] = [(root, None)]
    while stack:
        node, parent = stack.pop()
        name = node.get("name")
        if not isinstance(name, str):
            raise TaxonomyError("a taxonomy node has no 'name'", path=path)
        if name not in out:  # a synset listed under two parents: the first one read
            out[name] = (frozenset(node.get("abilities") or {}),
                         tuple(node.get("categories") or ()), parent)
        stack.extend((child, name) for child in reversed(node.get("children") or []))
    return out


def covers(synset: str) -> bool:
    """Whether the taxonomy knows ``synset`` (``cookie.n.01``)."""
    return synset in _load()


def abilities(synset: str) -> frozenset[str]:
    """The taxonomy's abilities of ``synset`` (empty when it does not know it)."""
    entry = _load().get(synset)
    return entry[0] if entry else frozenset()


def has_ability(synset: str, ability: str) -> bool:
    """``ability`` is a key of :data:`ABILITIES` (``"cleaning_tool"``) or a taxonomy name."""
    return ABILITIES.get(ability, ability) in abilities(synset)


def is_cleaning_tool(synset: str) -> bool:
    """A thing a plan cleans with: a ``particleRemover`` (BEHAVIOR's wiping ability) that is
    neither worn (under ``clothing.n.01``), a container (``fillable``) nor part of the scene
    (``sceneObject``): BEHAVIOR's physics lets a sock, a backpack or a sofa wipe dust off, no
    plan's writer cleans with one. A cleansing agent (under ``cleansing_agent.n.01``: soap,
    detergent) also cleans what it is applied to."""
    found = abilities(synset)
    up = ancestors(synset)
    if "cleansing_agent.n.01" in up:
        return True
    return ("particleRemover" in found and not found & {"fillable", "sceneObject"}
            and "clothing.n.01" not in up)


def aliases(synset: str) -> tuple[str, ...]:
    """Other names of ``synset``: the object categories that model it (``fridge``,
    ``wine_fridge`` for ``electric_refrigerator.n.01``), its own lemma left out."""
    entry = _load().get(synset)
    lemma = synset.split(".n.")[0]
    return tuple(c for c in (entry[1] if entry else ()) if c != lemma)


def ancestors(synset: str) -> tuple[str, ...]:
    """The hypernyms of ``synset``, nearest first (``knife.n.01`` -> ``edge_tool.n.01``, ...)."""
    table = _load()
    chain: list[str] = []
    cur = table.get(synset)
    while cur is not None and cur[2] is not None and cur[2] not in chain:
        chain.append(cur[2])
        cur = table.get(cur[2])
    return tuple(chain)


__all__ = ["ABILITIES", "TAXONOMY_FILE", "TaxonomyError", "abilities", "aliases", "ancestors",
           "covers", "has_ability", "is_cleaning_tool", "taxonomy_path"]
