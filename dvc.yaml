# GaLa pipeline. Each stage calls one thin script in stages/; logic lives in gala_core/.
# Params come from params.yaml (composed from conf/ by Hydra).
stages:
  demo-data:
    cmd: python stages/demo_data.py --out data/demo --summary data/metrics/demo_data.json
    deps:
      - stages/demo_data.py
      - gala_core/pipeline/demo_data.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/io.py
      - gala_core/benchmarks/demo/frames.py
      - gala_core/benchmarks/demo/generate.py
      - gala_core/benchmarks/demo/planner.py
      - gala_core/benchmarks/demo/scene.py
      - gala_core/benchmarks/demo/templates.py
      - gala_core/data/bddl.py
      - gala_core/data/plans.py
      - gala_core/evaluation/simulator.py
      - gala_core/evaluation/grounding.py
      - gala_core/evaluation/goals.py
      - gala_core/scene/layout.py
    params:
      - demo_data
    outs:
      - data/demo
    metrics:
      - data/metrics/demo_data.json:
          cache: false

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
      - gala_core/benchmarks/registry.py
      - gala_core/benchmarks/actplan1k/dataset.py
      - gala_core/benchmarks/alfred/dataset.py
      - gala_core/benchmarks/demo/dataset.py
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
      - gala_core/benchmarks/alfred/scene.py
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

  area-label:
    cmd: >-
      python stages/area_label.py --samples data/samples.parquet --hyperedges
      data/hyperedges.parquet --out data/areas.parquet --metrics data/metrics/area_label.json
    deps:
      - data/samples.parquet
      - data/hyperedges.parquet
      - stages/area_label.py
      - gala_core/pipeline/area_label.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/data/bddl.py
      - gala_core/embeddings.py
      - gala_core/scene/areas.py
      - gala_core/scene/rooms.py
      - gala_core/scene/layout.py
      - gala_core/scene/generative.py
      - gala_core/benchmarks/alfred/dataset.py
    params:
      - area_label
    outs:
      - data/areas.parquet
    metrics:
      - data/metrics/area_label.json:
          cache: false

  counterfactual-score:
    cmd: >-
      python stages/counterfactual_score.py --samples data/samples.parquet --objects
      data/objects.parquet --out data/attribute_scores.parquet --metrics
      data/metrics/counterfactual.json
    deps:
      - data/samples.parquet
      - data/objects.parquet
      - stages/counterfactual_score.py
      - gala_core/pipeline/counterfactual_score.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/data/bddl.py
      - gala_core/embeddings.py
      - gala_core/scene/counterfactual.py
      - gala_core/scene/generative.py
      - gala_core/benchmarks/alfred/scene.py
    params:
      - counterfactual
      - dataset.root
    outs:
      - data/attribute_scores.parquet
    metrics:
      - data/metrics/counterfactual.json:
          cache: false

  render:
    cmd: >-
      python stages/render.py --samples data/samples.parquet --objects data/objects.parquet
      --hyperedges data/hyperedges.parquet --areas data/areas.parquet
      --attribute-scores data/attribute_scores.parquet --out data/render
    deps:
      - data/samples.parquet
      - data/objects.parquet
      - data/hyperedges.parquet
      - data/areas.parquet
      - data/attribute_scores.parquet
      - stages/render.py
      - gala_core/pipeline/render.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/scene/render.py
    params:
      - render
      - dataset.root
    outs:
      - data/render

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
      - gala_core/benchmarks/alfred/dataset.py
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

  sft-build:
    cmd: >-
      python stages/sft_build.py --samples data/samples.parquet --objects data/objects.parquet
      --knowledge data/tricl/knowledge.parquet --out data/sft
    deps:
      - data/samples.parquet
      - data/objects.parquet
      - data/tricl/knowledge.parquet
      - stages/sft_build.py
      - gala_core/config.py
      - gala_core/data/io.py
      - gala_core/data/plans.py
      - gala_core/data/schema.py
      - gala_core/errors.py
      - gala_core/pipeline/common.py
      - gala_core/pipeline/sft_build.py
      - gala_core/planning/records.py
      - gala_core/benchmarks/alfred/planner.py
      - gala_core/benchmarks/alfred/executor.py
      - gala_core/benchmarks/alfred/scene.py
    params:
      - sft
      - dataset.root
    outs:
      - data/sft

  finetune:
    cmd: >-
      python stages/finetune.py --sft data/sft --out data/finetune
      --metrics data/metrics/finetune.json
    deps:
      - data/sft
      - conf/accelerate
      - stages/finetune.py
      - gala_core/config.py
      - gala_core/data/bddl.py
      - gala_core/data/io.py
      - gala_core/data/plans.py
      - gala_core/data/schema.py
      - gala_core/embeddings.py
      - gala_core/errors.py
      - gala_core/pipeline/common.py
      - gala_core/pipeline/finetune.py
      - gala_core/planning/internvl.py
      - gala_core/planning/records.py
      - gala_core/planning/tiny.py
      - gala_core/planning/train.py
    params:
      - finetune
      - sft.target
      - dataset.root
    # data/finetune/checkpoints/ (resume state, git-ignored) is deliberately not an out:
    # DVC must not delete it before a rerun, and its contents never decide a result.
    outs:
      - data/finetune/model
    metrics:
      - data/metrics/finetune.json:
          cache: false
      - data/finetune/dvclive/metrics.json:
          cache: false
    plots:
      - data/finetune/dvclive/plots/metrics:
          x: step
          cache: false

  predict:
    cmd: >-
      python stages/predict.py --sft data/sft --objects data/objects.parquet
      --model data/finetune/model --out data/predictions
    deps:
      - data/sft
      - data/objects.parquet
      - data/finetune/model
      - stages/predict.py
      - gala_core/config.py
      - gala_core/data/bddl.py
      - gala_core/data/io.py
      - gala_core/data/plans.py
      - gala_core/data/schema.py
      - gala_core/embeddings.py
      - gala_core/errors.py
      - gala_core/evaluation/goals.py
      - gala_core/evaluation/grounding.py
      - gala_core/evaluation/simulator.py
      - gala_core/pipeline/common.py
      - gala_core/pipeline/predict.py
      - gala_core/planning/decoding.py
      - gala_core/planning/internvl.py
      - gala_core/planning/records.py
      - gala_core/planning/retrieval.py
      - gala_core/planning/tiny.py
      - gala_core/benchmarks/alfred/planner.py
      - gala_core/benchmarks/alfred/executor.py
      - gala_core/benchmarks/alfred/scene.py
    params:
      - planner
      - finetune
      - dataset.root
      - dataset.name
      - dataset.retrieval_query
      - evaluate.simulator
      - evaluate.grounding_threshold
      - evaluate.alfred
    outs:
      - data/predictions

  fit-judge:
    cmd: >-
      python stages/fit_judge.py --out gala_core/resources/corr_judge.json
      --report data/metrics/fit_judge.json
    deps:
      - stages/fit_judge.py
      - gala_core/pipeline/fit_judge.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/benchmarks/registry.py
      - gala_core/benchmarks/actplan1k/dataset.py
      - gala_core/benchmarks/alfred/dataset.py
      - gala_core/benchmarks/demo/dataset.py
      - gala_core/data/bddl.py
      - gala_core/data/plans.py
      - gala_core/embeddings.py
      - gala_core/benchmarks/alfred/executor.py
      - gala_core/evaluation/goals.py
      - gala_core/evaluation/grounding.py
      - gala_core/evaluation/judge.py
      - gala_core/evaluation/judge_fit.py
      - gala_core/evaluation/lcs.py
      - gala_core/evaluation/metrics.py
      - gala_core/evaluation/reports.py
      - gala_core/evaluation/simulator.py
      - gala_core/benchmarks/alfred/scene.py
    params:
      - evaluate.simulator
      - evaluate.lcs_threshold
      - evaluate.grounding_threshold
      - evaluate.judge_fit
    outs:
      # committed (git keeps it): `gala evaluate` loads it in a fresh clone without DVC cache;
      # persist: a refit that fails (no ActPlan-1K here) must not delete the shipped judge
      - gala_core/resources/corr_judge.json:
          cache: false
          persist: true
    metrics:
      - data/metrics/fit_judge.json:
          cache: false
          persist: true

  evaluate:
    cmd: >-
      python stages/evaluate.py --samples data/samples.parquet --out data/eval
      --predictions data/predictions
    deps:
      - data/samples.parquet
      - data/predictions
      - stages/evaluate.py
      - gala_core/pipeline/evaluate.py
      - gala_core/pipeline/common.py
      - gala_core/config.py
      - gala_core/errors.py
      - gala_core/data/schema.py
      - gala_core/data/io.py
      - gala_core/benchmarks/actplan1k/dataset.py
      - gala_core/data/bddl.py
      - gala_core/data/plans.py
      - gala_core/embeddings.py
      - gala_core/benchmarks/alfred/executor.py
      - gala_core/evaluation/goals.py
      - gala_core/evaluation/grounding.py
      - gala_core/evaluation/judge.py
      - gala_core/evaluation/lcs.py
      - gala_core/evaluation/metrics.py
      - gala_core/evaluation/planner_rows.py
      - gala_core/evaluation/reports.py
      - gala_core/evaluation/simulator.py
      - gala_core/resources/corr_judge.json
      - gala_core/benchmarks/alfred/scene.py
      - gala_core/benchmarks/alfred/planner.py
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
      - data/eval/planner.json:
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
          y: judge
          title: Corr (the judge) vs human correctness labels
          cache: false
