"""ALFRED: reading json_2.1.0 (``dataset``), its AI2-THOR scene (``scene``), and its own
executor with the task types' goals (``executor``), which is also its Corr."""
