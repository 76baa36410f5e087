"""BEHAVIOR-style BDDL problems: parsing, repair and typed structures.

One module reads every BDDL problem the pipeline touches (prepare, detect, evaluate).

Why our own parser and not StanfordVL's ``bddl`` package: ``bddl.parsing.parse_problem`` does
read these files offline, but it returns untyped nested lists, silently accepts the upstream
annotation errors ActPlan-1K ships (``plaything_n.01`` types, ``?x_1`` inside the body of a
quantifier over ``?x``, objects used but never declared) and gives no position for a syntax
error. We need typed structures, a repair log per instance and messages that name the file and
the offending term. ``tests/test_bddl.py`` cross-checks our object and init sets against the
``bddl`` package on every shipped problem it accepts.

Conventions (BEHAVIOR-100):
- an *instance* is ``<category>_<k>``, a category is a WordNet synset ``lemma.n.NN``;
- in ``:goal``, ground instances are written ``?cookie.n.01_1`` and quantified variables
  ``?cookie.n.01``; we store instances without ``?`` and variables with it;
- ``(inroom obj room)`` names a room, which is not an object.

Repairs (each recorded in :attr:`BddlProblem.warnings`, never silent):
- ``lemma_n.NN`` (an underscore for the dot) is read as ``lemma.n.NN``;
- ``?x_k`` inside the body of a quantifier binding ``?x`` is read as the variable ``?x``:
  the instance reading makes the quantifier vacuous, which is never what an annotator meant;
- an instance used in ``:init``/``:goal`` but not declared is declared, when its name is
  ``<category>_<k>`` for a well-formed synset ``<category>``; one used in ``:goal`` only is
  also listed in :attr:`BddlProblem.goal_only` (its goal is unscorable:
  :attr:`BddlProblem.goal_problem`, which evaluation reports per sample).
Anything else that does not fit (unbalanced parentheses, unknown connective, wrong arity,
a term that is neither a variable in scope nor an instance) raises :class:`BddlError`.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

from gala_core.errors import BddlError

# Objects that are part of the scene but not objects a detector sees or a planner moves.
NON_OBJECT_CATEGORIES = frozenset({"agent.n.01", "floor.n.01"})

UNARY_STATES = frozenset(
    {
        "burnt", "cooked", "dusty", "frozen", "open", "sliced", "soaked", "stained",
        "toggled_on", "perished", "clean", "broken", "assembled", "folded", "unfolded",
        "wet", "melted", "closed", "empty", "hot", "cold",
    }
)
BINARY_RELATIONS = frozenset(
    {"ontop", "inside", "onfloor", "under", "nextto", "touching", "inroom", "attached",
     "covered", "overlaid", "draped", "contains"}
)

_SYNSET = r"[A-Za-z][A-Za-z0-9_\-']*\.n\.\d+"
_SYNSET_RE = re.compile(rf"^{_SYNSET}$")
_INSTANCE_RE = re.compile(rf"^({_SYNSET})_(\d+)$")
_UNDERSCORE_TYPO_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_\-']*?)_n\.(\d+)((?:_\d+)?)$")

QUANTIFIERS = ("forall", "exists", "forn", "forpairs", "fornpairs")


# --------------------------------------------------------------------------------------------
# Typed structures


@dataclass(frozen=True)
class Atom:
    """A predicate applied to terms: instances (``cookie.n.01_1``), variables (``?cookie.n.01``)
    or, for ``inroom``, a room name."""

    predicate: str
    args: tuple[str, ...]

    def __str__(self) -> str:
        return f"({self.predicate} {' '.join(self.args)})"


@dataclass(frozen=True)
class Literal:
    """An ``:init`` fact, possibly negated (``(not (open cabinet.n.01_1))``)."""

    atom: Atom
    positive: bool = True


@dataclass(frozen=True)
class Not:
    child: "Formula"


@dataclass(frozen=True)
class And:
    children: tuple["Formula", ...]


@dataclass(frozen=True)
class Or:
    children: tuple["Formula", ...]


@dataclass(frozen=True)
class Imply:
    antecedent: "Formula"
    consequent: "Formula"


@dataclass(frozen=True)
class Quantifier:
    """``forall``/``exists``/``forn`` bind one variable; ``forpairs``/``fornpairs`` bind two.

    Semantics (BEHAVIOR-100): forall / exists as usual; ``forn n``: at least n bindings satisfy
    the body; ``forpairs``: a one-to-one matching exists between the two categories' instances
    in which every pair satisfies the body, covering every instance of the smaller category;
    ``fornpairs n``: a matching of at least n disjoint pairs exists.
    """

    kind: str
    variables: tuple[tuple[str, str], ...]  # ((?var, category), ...)
    body: "Formula"
    n: int | None = None


Formula = Union[Atom, Not, And, Or, Imply, Quantifier]


@dataclass(frozen=True)
class BddlObject:
    name: str  # cookie.n.01_1
    category: str  # cookie.n.01

    @property
    def label(self) -> str:
        return category_label(self.category)


@dataclass
class BddlProblem:
    name: str
    domain: str
    objects: dict[str, str]  # instance -> category, in declaration order
    init: list[Literal]
    goal: Formula
    source: str = "<string>"
    warnings: list[str] = field(default_factory=list)
    #: instances named only in ``:goal`` (not in ``:objects``, not in ``:init``): declared so the
    #: goal reads, but the scene has no such thing, so the goal cannot be scored as written
    goal_only: list[str] = field(default_factory=list)

    @property
    def goal_problem(self) -> str | None:
        """Why the goal cannot be scored (a per-sample problem), or None when it can."""
        if not self.goal_only:
            return None
        return (f"unscorable goal: :goal names {', '.join(self.goal_only)}, declared nowhere "
                "else (not in :objects, not in :init): the scene has no such object, so the "
                "goal cannot be scored as written")

    @property
    def rooms(self) -> dict[str, str]:
        """instance -> room, from ``(inroom x room)`` facts."""
        return {
            lit.atom.args[0]: lit.atom.args[1]
            for lit in self.init
            if lit.positive and lit.atom.predicate == "inroom" and len(lit.atom.args) == 2
        }

    def instances_of(self, category: str) -> list[str]:
        return [name for name, cat in self.objects.items() if cat == category]

    def scene_objects(self) -> list[BddlObject]:
        """Every declared instance except the agent and floors (rooms are not objects)."""
        return [
            BddlObject(name, cat)
            for name, cat in self.objects.items()
            if cat not in NON_OBJECT_CATEGORIES
        ]


def category_label(category: str) -> str:
    """``electric_refrigerator.n.01`` -> ``electric refrigerator``."""
    lemma = category.split(".n.")[0] if ".n." in category else category
    return lemma.replace("_", " ")


def instance_category(name: str) -> str | None:
    m = _INSTANCE_RE.match(name)
    return m.group(1) if m else None


def atoms(formula: Formula) -> Iterator[Atom]:
    """Every atom of a formula, in order."""
    if isinstance(formula, Atom):
        yield formula
    elif isinstance(formula, Not):
        yield from atoms(formula.child)
    elif isinstance(formula, (And, Or)):
        for child in formula.children:
            yield from atoms(child)
    elif isinstance(formula, Imply):
        yield from atoms(formula.antecedent)
        yield from atoms(formula.consequent)
    elif isinstance(formula, Quantifier):
        yield from atoms(formula.body)


# --------------------------------------------------------------------------------------------
# S-expressions


@dataclass
class _Node:
    """A parenthesised list or a bare token, with its 1-based line for error messages."""

    value: Union[str, list["_Node"]]
    line: int

    @property
    def is_list(self) -> bool:
        return isinstance(self.value, list)

    def text(self) -> str:
        if not self.is_list:
            return str(self.value)
        return "(" + " ".join(child.text() for child in self.value) + ")"


_TOKEN_RE = re.compile(r"\(|\)|[^\s()]+")


def _read_sexpr(text: str, source: str) -> _Node:
    stack: list[_Node] = []
    root: _Node | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split(";", 1)[0]
        for match in _TOKEN_RE.finditer(line):
            tok = match.group(0)
            if tok == "(":
                node = _Node([], lineno)
                if stack:
                    stack[-1].value.append(node)  # type: ignore[union-attr]
                elif root is not None:
                    raise BddlError(f"line {lineno}: text after the closing ')' of the problem",
                                    path=source)
                else:
                    root = node
                stack.append(node)
            elif tok == ")":
                if not stack:
                    raise BddlError(f"line {lineno}: unbalanced ')'", path=source)
                stack.pop()
            else:
                if not stack:
                    raise BddlError(f"line {lineno}: token {tok!r} outside '(define ...)'",
                                    path=source)
                stack[-1].value.append(_Node(tok, lineno))  # type: ignore[union-attr]
    if stack:
        raise BddlError(
            f"line {stack[-1].line}: '(' is never closed (unbalanced parentheses)", path=source
        )
    if root is None:
        raise BddlError("empty file: no '(define ...)' found", path=source)
    return root


# --------------------------------------------------------------------------------------------
# Problem parsing


class _ProblemParser:
    def __init__(self, source: str):
        self.source = source
        self.warnings: list[str] = []
        self.objects: dict[str, str] = {}
        self.goal_only: list[str] = []

    def error(self, node: _Node, message: str) -> BddlError:
        return BddlError(f"line {node.line}: {message}", path=self.source)

    def warn(self, message: str) -> None:
        if message not in self.warnings:
            self.warnings.append(message)

    # -- names ------------------------------------------------------------------------------

    def fix_synset_typo(self, name: str, where: str) -> str:
        m = _UNDERSCORE_TYPO_RE.match(name)
        if m and not _SYNSET_RE.match(name) and not _INSTANCE_RE.match(name):
            fixed = f"{m.group(1)}.n.{m.group(2)}{m.group(3)}"
            self.warn(f"{where}: read '{name}' as '{fixed}' (underscore for dot in synset)")
            return fixed
        return name

    def instance(self, name: str, node: _Node, where: str) -> str:
        """Resolve a ground term to a declared instance, declaring it when unambiguous."""
        name = self.fix_synset_typo(name, where)
        if name in self.objects:
            return name
        category = instance_category(name)
        if category is None:
            raise self.error(node, f"{where}: '{name}' is not a declared object and not of the "
                                   "form <lemma>.n.<NN>_<k>")
        self.objects[name] = category
        if where == ":goal":  # :init is read first: this one is in the goal only
            self.goal_only.append(name)
        self.warn(f"{where}: object '{name}' is used but not declared; declared it as "
                  f"'{category}'")
        return name

    # -- sections ---------------------------------------------------------------------------

    def parse(self, root: _Node) -> BddlProblem:
        items = root.value
        if not root.is_list or not items or items[0].value != "define":
            raise self.error(root, "a problem starts with '(define (problem NAME) ...)'")
        sections: dict[str, _Node] = {}
        name = domain = ""
        for node in items[1:]:
            if not node.is_list or not node.value:
                raise self.error(node, f"unexpected {node.text()!r} in '(define ...)'")
            head = node.value[0].value
            if head == "problem":
                name = node.value[1].value if len(node.value) > 1 else ""
            elif head == ":domain":
                domain = node.value[1].value if len(node.value) > 1 else ""
            elif head in (":objects", ":init", ":goal"):
                if head in sections:
                    raise self.error(node, f"section {head} appears twice")
                sections[head] = node
            else:
                raise self.error(node, f"unknown section {head!r}")
        for required in (":objects", ":init", ":goal"):
            if required not in sections:
                raise BddlError(f"missing section {required}", path=self.source)

        self.parse_objects(sections[":objects"])
        init = [self.parse_init_fact(n) for n in sections[":init"].value[1:]]
        goal_nodes = sections[":goal"].value[1:]
        if len(goal_nodes) != 1:
            raise self.error(sections[":goal"], ":goal holds exactly one formula "
                                                f"(found {len(goal_nodes)})")
        goal = self.parse_formula(goal_nodes[0], scope={})
        return BddlProblem(str(name), str(domain), dict(self.objects), init, goal,
                           source=self.source, warnings=list(self.warnings),
                           goal_only=list(self.goal_only))

    def parse_objects(self, section: _Node) -> None:
        pending: list[tuple[str, _Node]] = []
        tokens = section.value[1:]
        i = 0
        while i < len(tokens):
            tok = tokens[i]
            if tok.is_list:
                raise self.error(tok, f":objects holds names and types, not {tok.text()!r}")
            if tok.value == "-":
                if i + 1 >= len(tokens) or tokens[i + 1].is_list:
                    raise self.error(tok, ":objects: '-' is not followed by a type")
                category = self.fix_synset_typo(str(tokens[i + 1].value), ":objects")
                if not _SYNSET_RE.match(category):
                    raise self.error(tokens[i + 1],
                                     f":objects: type '{category}' is not a synset <lemma>.n.<NN>")
                if not pending:
                    raise self.error(tok, f":objects: type '{category}' has no objects before it")
                for inst, node in pending:
                    inst = self.fix_synset_typo(inst, ":objects")
                    if inst in self.objects:
                        raise self.error(node, f":objects: '{inst}' is declared twice")
                    inst_cat = instance_category(inst)
                    if inst_cat != category:
                        self.warn(f":objects: '{inst}' is declared with type '{category}'")
                    self.objects[inst] = category
                pending = []
                i += 2
                continue
            pending.append((str(tok.value), tok))
            i += 1
        if pending:
            raise self.error(pending[0][1], f":objects: '{pending[0][0]}' has no '- type'")

    def parse_init_fact(self, node: _Node) -> Literal:
        if not node.is_list or not node.value:
            raise self.error(node, f":init: expected a fact, got {node.text()!r}")
        head = node.value[0].value
        if head == "not":
            if len(node.value) != 2:
                raise self.error(node, ":init: 'not' takes one fact")
            inner = self.parse_init_fact(node.value[1])
            return Literal(inner.atom, positive=not inner.positive)
        atom = self.parse_atom(node, scope=None, where=":init")
        return Literal(atom)

    def parse_atom(self, node: _Node, scope: dict[str, str] | None, where: str) -> Atom:
        parts = node.value
        if any(p.is_list for p in parts):
            raise self.error(node, f"{where}: {node.text()!r} is not an atom")
        predicate = str(parts[0].value)
        if not re.match(r"^[A-Za-z][\w\-]*$", predicate):
            raise self.error(node, f"{where}: {predicate!r} is not a predicate name")
        args: list[str] = []
        for k, part in enumerate(parts[1:]):
            term = str(part.value)
            if predicate == "inroom" and k == 1:
                args.append(term.lstrip("?"))  # a room, not an object
            elif scope is None:
                args.append(self.instance(term.lstrip("?"), part, where))
            else:
                args.append(self.goal_term(term, part, scope))
        if predicate in UNARY_STATES and len(args) != 1:
            raise self.error(node, f"{where}: '{predicate}' takes 1 argument, got {len(args)} "
                                   f"in {node.text()}")
        if predicate in BINARY_RELATIONS and len(args) != 2:
            raise self.error(node, f"{where}: '{predicate}' takes 2 arguments, got {len(args)} "
                                   f"in {node.text()}")
        return Atom(predicate, tuple(args))

    def goal_term(self, term: str, node: _Node, scope: dict[str, str]) -> str:
        if term in scope:
            return term
        if term.startswith("?"):
            fixed = self.fix_synset_typo(term[1:], ":goal")
            if "?" + fixed in scope:
                return "?" + fixed
            m = _INSTANCE_RE.match(fixed)
            if m and "?" + m.group(1) in scope:
                var = "?" + m.group(1)
                self.warn(f":goal: read '{term}' inside the quantifier over '{var}' as the "
                          f"variable '{var}'")
                return var
            if _SYNSET_RE.match(fixed):
                raise self.error(node, f":goal: variable '{term}' is not bound by any quantifier")
            return self.instance(fixed, node, ":goal")
        return self.instance(term, node, ":goal")

    def parse_formula(self, node: _Node, scope: dict[str, str]) -> Formula:
        if not node.is_list or not node.value:
            raise self.error(node, f":goal: expected a formula, got {node.text()!r}")
        head = node.value[0].value
        rest = node.value[1:]
        if head == "and" or head == "or":
            children = tuple(self.parse_formula(c, scope) for c in rest)
            return And(children) if head == "and" else Or(children)
        if head == "not":
            if len(rest) != 1:
                raise self.error(node, ":goal: 'not' takes one formula")
            return Not(self.parse_formula(rest[0], scope))
        if head == "imply":
            if len(rest) != 2:
                raise self.error(node, ":goal: 'imply' takes two formulas")
            return Imply(self.parse_formula(rest[0], scope), self.parse_formula(rest[1], scope))
        if head in QUANTIFIERS:
            return self.parse_quantifier(str(head), node, rest, scope)
        if isinstance(head, list):
            raise self.error(node, f":goal: {node.text()!r} is not a formula")
        return self.parse_atom(node, scope, ":goal")

    def parse_quantifier(self, kind: str, node: _Node, rest: list[_Node],
                         scope: dict[str, str]) -> Quantifier:
        n: int | None = None
        if kind in ("forn", "fornpairs"):
            if not rest or not rest[0].is_list or len(rest[0].value) != 1:
                raise self.error(node, f":goal: '{kind}' starts with a count, e.g. ({kind} (2) ...)")
            try:
                n = int(str(rest[0].value[0].value))
            except ValueError:
                raise self.error(rest[0], f":goal: '{kind}' count {rest[0].text()!r} is not an "
                                          "integer") from None
            rest = rest[1:]
        n_vars = 2 if kind.endswith("pairs") else 1
        if len(rest) != n_vars + 1:
            raise self.error(node, f":goal: '{kind}' takes {n_vars} variable declaration(s) and "
                                   "a body")
        variables = []
        inner = dict(scope)
        for decl in rest[:n_vars]:
            parts = decl.value if decl.is_list else []
            if len(parts) != 3 or parts[1].value != "-" or any(p.is_list for p in parts):
                raise self.error(decl, f":goal: '{kind}' variable declaration must be "
                                       f"(?var - category), got {decl.text()!r}")
            var = str(parts[0].value)
            category = self.fix_synset_typo(str(parts[2].value), ":goal")
            if not var.startswith("?"):
                raise self.error(decl, f":goal: variable '{var}' must start with '?'")
            var = "?" + self.fix_synset_typo(var[1:], ":goal")
            variables.append((var, category))
            inner[var] = category
        body = self.parse_formula(rest[n_vars], inner)
        return Quantifier(kind, tuple(variables), body, n)


def parse_problem(text: str, source: str | Path = "<string>") -> BddlProblem:
    """Parse the text of a BDDL problem; raise :class:`BddlError` naming ``source`` on errors."""
    source = str(source)
    root = _read_sexpr(text, source)
    return _ProblemParser(source).parse(root)


def load_problem(path: str | Path) -> BddlProblem:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise BddlError(f"cannot read BDDL problem: {exc.strerror}", path=path) from None
    except UnicodeDecodeError:
        raise BddlError("not a UTF-8 text file", path=path) from None
    return parse_problem(text, source=path)
