"""The pipeline's stages as functions of (params, input paths, output paths).

``stages/<name>.py`` are thin entry points that DVC calls; each stage's logic lives in its own
module here (so ``dvc.yaml`` can depend on exactly the code a stage runs) and tests reach it.
Import a stage from its module (``from gala_core.pipeline.cluster import cluster``): this
package imports nothing, so a stage's import closure is only the code it runs.
Each stage reads only the params sections ``dvc.yaml`` declares for it, writes its artifacts
atomically and prints a one-line summary.
"""
