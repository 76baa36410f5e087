"""Gold plans by greedy best-first search over the project's simulator.

The search state is the simulator's own :class:`~gala_core.evaluation.simulator.WorldState`;
a successor is one plan step executed by :func:`~gala_core.evaluation.simulator.execute_step`
(the rule table of ``docs/simulator.md``), so a plan the search returns is, step by step, a plan
the evaluator executes. The goal of the search is the template's ground *targets* (one
assignment satisfying the BDDL goal); the plan is then re-simulated from ``:init`` and kept only
if every step executes and the BDDL ``:goal`` itself holds.

Successors are the steps that can make progress: walk to where a target object is, open the
container it is in or goes into, grab it (or the tool a treatment needs), place a held object,
treat it (clean / wipe / wash / dust with a held tool, thaw), close or switch on an appliance
whose loading is done. Ordering constraints a careful person keeps are part of the successor
rule: nothing is placed on a surface that still has to be cleaned, and an object is treated
before it is put away.

The heuristic h(s) sums, over unsatisfied targets, a relaxed count of the steps each still needs
(walk, open, grab, walk, place; walk, fetch tool, clean). Priority (h, plan length, insertion
order): deterministic, and short plans first among equals. Search runs under a stricter
simulator configuration than the evaluator's (:func:`planning_config`: two hands, tools
required, no implicit grab), and every plan is checked under both, so the plans also hold under
the reading ``evaluate.simulator`` gives the evaluator.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Sequence
from dataclasses import replace

from gala_core.benchmarks.demo.scene import compact_ref, ref
from gala_core.benchmarks.demo.templates import Target
from gala_core.data.bddl import Atom, BddlProblem
from gala_core.data.plans import parse_step
from gala_core.evaluation.grounding import Grounder
from gala_core.evaluation.simulator import (
    SimConfig,
    WorldState,
    execute_step,
    initial_state,
    simulate,
)


def planning_config(evaluation: SimConfig) -> SimConfig:
    """The search's rules: the evaluator's, made harsher (two hands, tools required, no
    implicit grab, the strict reading), so that a plan found under them holds under both."""
    return replace(evaluation, hand_capacity=2, proximity="spot", require_open=True,
                   clean_needs_tool=True, slice_needs_tool=True, strict_affordances=True,
                   implicit_grab=False, reading="strict")
PLACE_VERB = {"inside": "place_inside", "ontop": "place_on_top"}
TOOL_STATES = ("stained", "dusty")


class _Search:
    def __init__(self, problem: BddlProblem, targets: Sequence[Target], tools: Sequence[str],
                 clean_verb: str, config: SimConfig):
        self.problem = problem
        self.targets = list(targets)
        self.tools = list(tools)
        self.clean_verb = clean_verb
        self.config = config
        self.grounder = Grounder(problem, embedder=None)
        self.capacity = config.hand_capacity or 10**9

    # -- state queries --------------------------------------------------------------------

    @staticmethod
    def sat(s: WorldState, t: Target) -> bool:
        positive, pred, args = t
        return s.holds(Atom(pred, args)) == positive

    def reach(self, s: WorldState, x: str) -> bool:
        return x in s.held or s.can_reach(x, self.config.proximity)

    @staticmethod
    def closed(s: WorldState, c: str) -> bool:
        return c in s.openable and ("open", c) not in s.facts

    def tool_held(self, s: WorldState) -> str | None:
        return next((t for t in self.tools if t in s.held), None)

    def pending(self, s: WorldState) -> list[Target]:
        return [t for t in self.targets if not self.sat(s, t)]

    @staticmethod
    def untreated(pending: list[Target], x: str) -> bool:
        """``x`` still has a state to change (cleaning, thawing) before it may be placed."""
        return any(not pos and pred in ("stained", "dusty", "frozen") and args[0] == x
                   for pos, pred, args in pending)

    # -- heuristic ------------------------------------------------------------------------

    def cost(self, s: WorldState, t: Target) -> int:
        positive, pred, args = t
        if self.sat(s, t):
            return 0
        if positive and pred in PLACE_VERB:
            o, c = args
            n = 1
            if o in s.held:
                n += 0 if self.reach(s, c) else 1
            else:
                n += 2 + (0 if self.reach(s, o) else 1) + (1 if s.closed_container(o) else 0)
            if pred == "inside" and self.closed(s, c):
                n += 1
            return n
        x = args[0]
        n = 1 + (0 if self.reach(s, x) else 1)
        if not positive and pred in TOOL_STATES and self.tool_held(s) is None:
            n += 2 + min((1 if s.closed_container(tl) else 0 for tl in self.tools), default=0)
        return n

    def h(self, s: WorldState) -> int:
        return sum(self.cost(s, t) for t in self.targets)

    # -- successors -----------------------------------------------------------------------

    def candidates(self, s: WorldState) -> list[str]:
        pending = self.pending(s)
        steps: list[str] = []
        tool = self.tool_held(s)
        placements = [(pred, *args) for pos, pred, args in pending if pos and pred in PLACE_VERB]
        into = {c for pred, _, c in placements if pred == "inside"}
        for pos, pred, args in pending:
            x = args[0]
            if not self.reach(s, x):
                continue
            if not pos and pred in TOOL_STATES and tool is not None:
                steps.append(f"{self.clean_verb}({ref(x)})" if x in s.held
                             else f"{self.clean_verb}({ref(x)}, {ref(tool)})")
            elif not pos and pred == "frozen":
                steps.append(f"thaw({ref(x)})")
            elif not pos and pred == "open" and x not in into:
                steps.append(f"close({ref(x)})")
            elif pos and pred == "open":
                steps.append(f"open({ref(x)})")
            elif pos and pred == "toggled_on" and x not in into and not any(
                    t[1] == "open" and t[2] == (x,) for t in pending):
                steps.append(f"switch_on({ref(x)})")
        for pred, o, c in placements:
            if (o in s.held and self.reach(s, c) and not (pred == "inside" and self.closed(s, c))
                    and not self.untreated(pending, o) and not self.untreated(pending, c)):
                steps.append(f"{PLACE_VERB[pred]}({ref(c)}, {ref(o)})")
        needs_tool = tool is None and any(not pos and pred in TOOL_STATES
                                          for pos, pred, _ in pending)
        movers = [o for _, o, _ in placements if o not in s.held]
        fetch = list(dict.fromkeys(movers + (self.tools if needs_tool else [])))
        containers = list(dict.fromkeys(
            [c for c in into] + [s.closed_container(x) for x in fetch if s.closed_container(x)]))
        for c in containers:
            if self.closed(s, c) and self.reach(s, c):
                steps.append(f"open({ref(c)})")
        if len(s.held) < self.capacity:
            for x in fetch:
                if x not in s.held and self.reach(s, x) and not s.closed_container(x):
                    steps.append(f"grab({ref(x)})")
        places = fetch + [c for _, _, c in placements] + [args[0] for _, _, args in pending]
        for x in dict.fromkeys(places):
            if x in s.held:
                continue
            spot = s.spot(x)
            dest = x if s.objects.get(spot) == "floor.n.01" else spot
            if s.agent_at != dest and dest in s.objects:
                steps.append(f"walk_to({ref(dest)})")
        return list(dict.fromkeys(steps))

    def step(self, s: WorldState, text: str) -> WorldState | None:
        nxt = s.copy()
        rec = execute_step(nxt, parse_step(text), self.grounder, self.config)
        return nxt if rec["ok"] else None

    @staticmethod
    def key(s: WorldState) -> tuple:
        return (frozenset(s.facts), tuple(s.held), s.agent_at, s.agent_spot)

    def run(self, max_expansions: int) -> list[str] | None:
        start = initial_state(self.problem, self.config)
        tie = itertools.count()
        frontier = [(self.h(start), 0, next(tie), start, ())]
        seen = {self.key(start)}
        for _ in range(max_expansions):
            if not frontier:
                return None
            h, _, _, s, plan = heapq.heappop(frontier)
            if h == 0:
                return list(plan)
            for text in self.candidates(s):
                nxt = self.step(s, text)
                if nxt is None:
                    continue
                k = self.key(nxt)
                if k in seen:
                    continue
                seen.add(k)
                heapq.heappush(frontier, (self.h(nxt), len(plan) + 1, next(tie), nxt,
                                          plan + (text,)))
        return None


def find_plan(problem: BddlProblem, targets: Sequence[Target], *, tools: Sequence[str] = (),
              clean_verb: str = "clean", evaluation: SimConfig,
              max_expansions: int = 5000) -> list[str] | None:
    """A plan (steps in the first annotation style) reaching every target under
    :func:`planning_config` of ``evaluation``, or None."""
    return _Search(problem, targets, tools, clean_verb,
                   planning_config(evaluation)).run(max_expansions)


#: the second annotator's words for the same actions: other spellings the verb table holds
#: (annotators wrote them in train plans), so the evaluator reads them as the same action; a
#: verb the table lists no other spelling for (walk_to, place_inside, close) keeps its own
STYLE_2_VERBS = {"grab": "collect", "place_on_top": "place", "thaw": "defrost",
                 "clean": "clean_items"}
WALKING = ("room", "object")


def second_style(plan: Sequence[str], problem: BddlProblem | None = None,
                 rng=None, evaluation: SimConfig | None = None) -> list[str]:
    """The same activity as a second annotator writes it.

    Always: compact names (``basket1``), the object before the target in placements
    (``place_inside(cookie2, basket1)``) and other spellings of the verb table (``collect``).
    With ``problem``, a seeded ``rng`` and the ``evaluation`` config also, when the result still
    executes and reaches the goal (:func:`check_plan`): coarser or finer walking (``room``: one walk per room instead of
    one per piece of furniture; ``object``: walk to the object itself before grabbing it,
    drawn by ``rng``) and another order of independent steps (two grabs in a row, two
    placements in a row, swapped). Falls back step by step to the plain renaming.
    """
    steps = [parse_step(t) for t in plan]
    variants: list[list[tuple[str, list[str]]]] = []
    base = [(st.verb, list(st.args)) for st in steps]
    if problem is not None and rng is not None and evaluation is not None:
        walking = rng.choice(WALKING)
        walked = _rewalk(base, problem, walking, planning_config(evaluation))
        variants += [_reorder(walked), walked, _reorder(base)]
    variants.append(base)
    for v in variants:
        out = _render_style_2(v)
        if v is base or check_plan(problem, out, evaluation) is None:
            return out
    return _render_style_2(base)  # not reached: base is last


def _render_style_2(steps: list[tuple[str, list[str]]]) -> list[str]:
    out = []
    for verb, args in steps:
        args = [_compact(a) for a in args]
        if verb in ("place_inside", "place_on_top") and len(args) == 2:
            args = args[::-1]
        out.append(f"{STYLE_2_VERBS.get(verb, verb)}({', '.join(args)})")
    return out


def _rewalk(steps: list[tuple[str, list[str]]], problem: BddlProblem, walking: str,
            planning: SimConfig) -> list[tuple[str, list[str]]]:
    """Walks per room (dropping walks inside the room the agent is in) or to the object."""
    state = initial_state(problem, planning)
    by_ref = {ref(o): o for o in problem.objects}
    out: list[tuple[str, list[str]]] = []
    room_now = None
    for i, (verb, args) in enumerate(steps):
        if verb != "walk_to" or not args:
            out.append((verb, args))
            continue
        if walking == "object":
            nxt = steps[i + 1] if i + 1 < len(steps) else None
            if nxt and nxt[0] == "grab" and nxt[1]:
                out.append((verb, [nxt[1][0]]))
            else:
                out.append((verb, args))
            continue
        room = state.room_of(by_ref.get(args[0], args[0]))
        if room is None:
            out.append((verb, args))
            room_now = None
        elif room != room_now:
            out.append((verb, [room]))
            room_now = room
    return out


def _reorder(steps: list[tuple[str, list[str]]]) -> list[tuple[str, list[str]]]:
    """Swap the first two grabs in a row, and the first two placements into one target."""
    out = list(steps)
    for i in range(len(out) - 1):
        (v1, a1), (v2, a2) = out[i], out[i + 1]
        if v1 == v2 == "grab" and a1 != a2:
            out[i], out[i + 1] = out[i + 1], out[i]
            break
    for i in range(len(out) - 1):
        (v1, a1), (v2, a2) = out[i], out[i + 1]
        if v1 == v2 and v1 in PLACE_VERB.values() and a1[:1] == a2[:1] and a1 != a2:
            out[i], out[i + 1] = out[i + 1], out[i]
            break
    return out


def _compact(arg: str) -> str:
    lemma, _, k = arg.rpartition("_")
    return compact_ref(f"{lemma}.n.01_{k}") if k.isdigit() else arg


def check_plan(problem: BddlProblem, plan: Sequence[str], evaluation: SimConfig) -> str | None:
    """None when ``plan`` executes fully and reaches the BDDL goal under the search's rules and
    under ``evaluation``'s, else the first problem found."""
    for cfg in (planning_config(evaluation), evaluation):
        result = simulate(problem, list(plan), grounder=Grounder(problem, embedder=None),
                          config=cfg)
        if not result.fully_executable:
            i, reason = result.first_failure
            return f"step {i} ({plan[i]}) fails: {reason}"
        if not result.goal_satisfied:
            return f"goal not reached: {', '.join(result.unsatisfied)}"
    return None
