"""The pipeline's stages as functions of (params, input paths, output paths).

``stages/<name>.py`` are thin entry points that DVC calls; each stage's logic lives in its own
module here (so ``dvc.yaml`` can depend on exactly the code a stage runs) and tests reach it.
Each stage reads only the params sections ``dvc.yaml`` declares for it, writes its artifacts
atomically and prints a one-line summary.
"""

from gala_core.pipeline.cluster import cluster
from gala_core.pipeline.detect import detect
from gala_core.pipeline.evaluate import evaluate
from gala_core.pipeline.prepare import prepare

__all__ = ["prepare", "detect", "cluster", "evaluate"]
