"""Plans as step lists: splitting raw ActPlan-1K plan text into steps.

ActPlan-1K ships plans in two styles: one step per line (``plan_gold_*.txt``) or all steps on
one line separated by spaces (``finetuning_data.jsonl``: ``walk_to(x) grab(y) ...``).
"""

from __future__ import annotations

import re

# verb(args) with no nested parentheses; the verb may hold letters, digits, '_' and '-'.
_STEP_RE = re.compile(r"[A-Za-z_][\w\-]*\s*\([^()]*\)")


def split_steps(text: str) -> list[str]:
    """Split plan text into raw step strings, whitespace-normalised.

    Lines are steps when the text has several non-empty lines; otherwise ``verb(...)`` calls
    are steps. Text between calls that is not a call is kept as its own step, so garbage is
    scored as a failing step rather than silently dropped.
    """
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) > 1 and all(len(_STEP_RE.findall(ln)) <= 1 for ln in lines):
        return [" ".join(ln.split()) for ln in lines]
    steps: list[str] = []
    flat = " ".join(text.split())
    pos = 0
    for match in _STEP_RE.finditer(flat):
        gap = flat[pos:match.start()].strip(" ,;.")
        if gap:
            steps.append(gap)
        steps.append(" ".join(match.group(0).split()))
        pos = match.end()
    tail = flat[pos:].strip(" ,;.")
    if tail:
        steps.append(tail)
    return steps
