"""Object detection backends: x_i = (position p_i, label c_i, attribute text s_i) per sample.

``scene_graph`` (default) reads the BDDL problem; ``ultralytics`` runs an ultralytics detector
(YOLO-World in the paper) on the frames. Select with ``detect.backend``.
"""

from __future__ import annotations

from gala_core.errors import ConfigError

BACKENDS = ("scene_graph", "ultralytics")


def check_backend(name: object) -> str:
    if name not in BACKENDS:
        raise ConfigError(f"unknown detect.backend {name!r}; choose one of: "
                          f"{', '.join(BACKENDS)}", path="params.yaml")
    return str(name)
