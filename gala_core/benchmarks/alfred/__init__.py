"""ALFRED: reading json_2.1.0 (``dataset``), its 3-D scene (``scene``), its executor and task-type goals (``executor``)."""
