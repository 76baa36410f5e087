# GaLa pipeline. Each stage calls one thin script in stages/; logic lives in gala_core/.
# Params come from params.yaml (composed from conf/ by Hydra).
stages:
  prepare:
    cmd: python stages/prepare.py --out data/samples.parquet --summary data/metrics/prepare.json
    deps:
      - ${dataset.root}
      - stages/prepare.py
      - gala_core/pipeline/prepare.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/data/datasets
      - gala_core/data/bddl.py
      - gala_core/data/plans.py
    params:
      - dataset
    outs:
      - data/samples.parquet
    metrics:
      - data/metrics/prepare.json:
          cache: false

  detect:
    cmd: >-
      python stages/detect.py --samples data/samples.parquet --out data/objects.parquet
      --report data/detect_report.parquet
    deps:
      - data/samples.parquet
      - stages/detect.py
      - gala_core/pipeline/detect.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/data/bddl.py
      - gala_core/scene/detect
      - gala_core/scene/layout.py
    params:
      - detect
      - dataset.root
    outs:
      - data/objects.parquet
      - data/detect_report.parquet

  cluster:
    cmd: >-
      python stages/cluster.py --objects data/objects.parquet --hyperedges data/hyperedges.parquet
      --incidence data/incidence.parquet --summary data/metrics/cluster.json
    deps:
      - data/objects.parquet
      - stages/cluster.py
      - gala_core/pipeline/cluster.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/scene/hypergraph.py
    params:
      - cluster
    outs:
      - data/hyperedges.parquet
      - data/incidence.parquet
    metrics:
      - data/metrics/cluster.json:
          cache: false

  evaluate:
    cmd: python stages/evaluate.py --samples data/samples.parquet --out data/eval
    deps:
      - data/samples.parquet
      - stages/evaluate.py
      - gala_core/pipeline/evaluate.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/data/datasets
      - gala_core/data/bddl.py
      - gala_core/data/plans.py
      - gala_core/embeddings.py
      - gala_core/evaluation
    params:
      - evaluate
    outs:
      - data/eval/samples
      - data/eval/table1.md:
          cache: false
      - data/eval/agreement.md:
          cache: false
      - data/eval/gold_failures.md:
          cache: false
    metrics:
      - data/eval/metrics.json:
          cache: false
      - data/eval/agreement.json:
          cache: false
      - data/eval/gold_failures.json:
          cache: false
      - data/eval/verb_coverage.json:
          cache: false
    plots:
      - data/eval/agreement_pairs.csv:
          template: confusion
          x: human
          y: simulator
          title: Simulator Corr vs human correctness labels
          cache: false

  tricl-encode:
    cmd: >-
      python stages/tricl_encode.py --objects data/objects.parquet
      --hyperedges data/hyperedges.parquet --incidence data/incidence.parquet
      --areas data/areas.parquet --scores data/attribute_scores.parquet
      --samples data/samples.parquet --out data/tricl --summary data/metrics/tricl.json
    deps:
      - data/objects.parquet
      - data/hyperedges.parquet
      - data/incidence.parquet
      - data/areas.parquet
      - data/attribute_scores.parquet
      - data/samples.parquet
      - stages/tricl_encode.py
      - gala_core/pipeline/tricl_encode.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/data/bddl.py
      - gala_core/embeddings.py
      - gala_core/scene/layout.py
      - gala_core/scene/rooms.py
      - gala_core/tricl
    params:
      - tricl
    outs:
      - data/tricl/node_embeddings.parquet
      - data/tricl/hyperedge_embeddings.parquet
      - data/tricl/membership.parquet
      - data/tricl/knowledge.parquet
      - data/tricl/encoder.pt
    metrics:
      - data/metrics/tricl.json:
          cache: false
      - data/tricl/live/metrics.json:
          cache: false
    plots:
      - data/tricl/live/plots/metrics:
          x: step
          cache: false
