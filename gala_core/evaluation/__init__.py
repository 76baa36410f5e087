"""Scoring plans: grounding, the symbolic simulator, goal checks, LCS, metrics and reports."""
