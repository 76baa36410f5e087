backend: scene_graph
# Deterministic 2-D layout of the BDDL scene graph (no boxes in the public release).
layout:
  room_gap: 10.0
  furniture_spacing: 3.0
  object_radius: 0.6
