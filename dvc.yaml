# GaLa pipeline. Each stage calls one thin script in stages/; logic lives in gala_core/.
# Params come from params.yaml (composed from conf/ by Hydra). Per-benchmark stages are a
# `foreach` over params.yaml's `benchmarks` (conf/benchmark/): `dvc repro evaluate@alfred`
# runs one; `dvc exp run -S 'benchmark=[actplan1k,alfred]'` runs the paper's two.
stages:
  demo-data:
    foreach: ${generated}
    do:
      cmd: >-
        python stages/demo_data.py --out data/households --summary data/metrics/demo_data.json --resources data/metrics/resources/demo-data.json
      deps:
        - gala_core/benchmarks/demo/frames.py
        - gala_core/benchmarks/demo/generate.py
        - gala_core/benchmarks/demo/planner.py
        - gala_core/benchmarks/demo/scene.py
        - gala_core/benchmarks/demo/templates.py
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/taxonomy.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/evaluation/goals.py
        - gala_core/evaluation/grounding.py
        - gala_core/evaluation/intended.py
        - gala_core/evaluation/simulator.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/demo_data.py
        - gala_core/scene/layout.py
        - stages/demo_data.py
      params:
        - demo_data
        - evaluate.simulator
        - evaluate.grounding_threshold
      outs:
        - data/households
        - data/metrics/demo_data.json:
            cache: false
        - data/metrics/resources/demo-data.json:
            cache: false

  prepare:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/prepare.py --benchmark ${key} --out data/${key}/samples.parquet
        --summary data/${key}/metrics/prepare.json --resources data/${key}/metrics/resources/prepare.json
      deps:
        - ${item.root}
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/prepare.py
        - stages/prepare.py
      params:
        - benchmarks.${key}.root
        - benchmarks.${key}.prepare
      outs:
        - data/${key}/samples.parquet
        - data/${key}/metrics/prepare.json:
            cache: false
        - data/${key}/metrics/resources/prepare.json:
            cache: false

  detect:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/detect.py --benchmark ${key} --samples data/${key}/samples.parquet --out
        data/${key}/objects.parquet --report data/${key}/detect_report.parquet --resources data/${key}/metrics/resources/detect.json
      deps:
        - data/${key}/samples.parquet
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/detect.py
        - gala_core/scene/detect/__init__.py
        - gala_core/scene/detect/scene_graph.py
        - gala_core/scene/detect/ultralytics_backend.py
        - gala_core/scene/layout.py
        - stages/detect.py
      params:
        - detect
        - benchmarks.${key}.root
      outs:
        - data/${key}/objects.parquet
        - data/${key}/detect_report.parquet
        - data/${key}/metrics/resources/detect.json:
            cache: false

  cluster:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/cluster.py --benchmark ${key} --objects data/${key}/objects.parquet
        --hyperedges data/${key}/hyperedges.parquet --incidence data/${key}/incidence.parquet
        --summary data/${key}/metrics/cluster.json --resources data/${key}/metrics/resources/cluster.json
      deps:
        - data/${key}/objects.parquet
        - gala_core/config.py
        - gala_core/data/io.py
        - gala_core/data/schema.py
        - gala_core/errors.py
        - gala_core/pipeline/cluster.py
        - gala_core/pipeline/common.py
        - gala_core/scene/hypergraph.py
        - stages/cluster.py
      params:
        - cluster
        - benchmarks.${key}.cluster_eps
      outs:
        - data/${key}/hyperedges.parquet
        - data/${key}/incidence.parquet
        - data/${key}/metrics/cluster.json:
            cache: false
        - data/${key}/metrics/resources/cluster.json:
            cache: false

  area-label:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/area_label.py --benchmark ${key} --samples data/${key}/samples.parquet
        --hyperedges data/${key}/hyperedges.parquet --out data/${key}/areas.parquet --metrics
        data/${key}/metrics/area_label.json --resources data/${key}/metrics/resources/area-label.json
      deps:
        - data/${key}/samples.parquet
        - data/${key}/hyperedges.parquet
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/area_label.py
        - gala_core/pipeline/common.py
        - gala_core/scene/areas.py
        - gala_core/scene/generative.py
        - gala_core/scene/layout.py
        - gala_core/scene/rooms.py
        - stages/area_label.py
      params:
        - area_label
      outs:
        - data/${key}/areas.parquet
        - data/${key}/metrics/area_label.json:
            cache: false
        - data/${key}/metrics/resources/area-label.json:
            cache: false

  counterfactual-score:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/counterfactual_score.py --benchmark ${key} --samples
        data/${key}/samples.parquet --objects data/${key}/objects.parquet --out
        data/${key}/attribute_scores.parquet --metrics data/${key}/metrics/counterfactual.json --resources data/${key}/metrics/resources/counterfactual-score.json
      deps:
        - data/${key}/samples.parquet
        - data/${key}/objects.parquet
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/counterfactual_score.py
        - gala_core/scene/counterfactual.py
        - gala_core/scene/generative.py
        - stages/counterfactual_score.py
      params:
        - counterfactual
        - benchmarks.${key}.root
      outs:
        - data/${key}/attribute_scores.parquet
        - data/${key}/metrics/counterfactual.json:
            cache: false
        - data/${key}/metrics/resources/counterfactual-score.json:
            cache: false

  render:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/render.py --benchmark ${key} --samples data/${key}/samples.parquet
        --objects data/${key}/objects.parquet --hyperedges data/${key}/hyperedges.parquet
        --areas data/${key}/areas.parquet --attribute-scores
        data/${key}/attribute_scores.parquet --out data/${key}/render --resources data/${key}/metrics/resources/render.json
      deps:
        - data/${key}/samples.parquet
        - data/${key}/objects.parquet
        - data/${key}/hyperedges.parquet
        - data/${key}/areas.parquet
        - data/${key}/attribute_scores.parquet
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/render.py
        - gala_core/scene/render.py
        - stages/render.py
      params:
        - render
        - benchmarks.${key}.root
      outs:
        - data/${key}/render
        - data/${key}/metrics/resources/render.json:
            cache: false

  tricl-encode:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/tricl_encode.py --benchmark ${key} --objects data/${key}/objects.parquet
        --hyperedges data/${key}/hyperedges.parquet --incidence data/${key}/incidence.parquet
        --areas data/${key}/areas.parquet --scores data/${key}/attribute_scores.parquet
        --samples data/${key}/samples.parquet --out data/${key}/tricl --summary
        data/${key}/metrics/tricl.json --resources data/${key}/metrics/resources/tricl-encode.json
      deps:
        - data/${key}/objects.parquet
        - data/${key}/hyperedges.parquet
        - data/${key}/incidence.parquet
        - data/${key}/areas.parquet
        - data/${key}/attribute_scores.parquet
        - data/${key}/samples.parquet
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/tricl_encode.py
        - gala_core/scene/areas.py
        - gala_core/scene/layout.py
        - gala_core/scene/rooms.py
        - gala_core/tricl/features.py
        - gala_core/tricl/instances.py
        - gala_core/tricl/knowledge.py
        - gala_core/tricl/layers.py
        - gala_core/tricl/losses.py
        - gala_core/tricl/masked.py
        - gala_core/tricl/models.py
        - gala_core/tricl/probe.py
        - gala_core/tricl/settings.py
        - gala_core/tricl/texts.py
        - gala_core/tricl/train.py
        - gala_core/tricl/views.py
        - stages/tricl_encode.py
      params:
        - tricl
        - benchmarks.${key}.tricl
        - area_label.taxonomy
      outs:
        - data/${key}/tricl/node_embeddings.parquet
        - data/${key}/tricl/hyperedge_embeddings.parquet
        - data/${key}/tricl/membership.parquet
        - data/${key}/tricl/knowledge.parquet
        - data/${key}/tricl/encoder.pt
        - data/${key}/metrics/tricl.json:
            cache: false
        - data/${key}/tricl/live/metrics.json:
            cache: false
        - data/${key}/metrics/resources/tricl-encode.json:
            cache: false
      plots:
        - data/${key}/tricl/live/plots/metrics:
            x: step
            cache: false

  sft-build:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/sft_build.py --benchmark ${key} --samples data/${key}/samples.parquet
        --objects data/${key}/objects.parquet --knowledge data/${key}/tricl/knowledge.parquet
        --out data/${key}/sft --resources data/${key}/metrics/resources/sft-build.json
      deps:
        - data/${key}/samples.parquet
        - data/${key}/objects.parquet
        - data/${key}/tricl/knowledge.parquet
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/sft_build.py
        - gala_core/planning/records.py
        - gala_core/tricl/knowledge.py
        - stages/sft_build.py
      params:
        - sft
        - benchmarks.${key}.root
      outs:
        - data/${key}/sft
        - data/${key}/metrics/resources/sft-build.json:
            cache: false

  finetune:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/finetune.py --benchmark ${key} --sft data/${key}/sft --out
        data/${key}/finetune --metrics data/${key}/metrics/finetune.json --resources data/${key}/metrics/resources/finetune.json
        --objects data/${key}/objects.parquet --hyperedges data/${key}/hyperedges.parquet
        --incidence data/${key}/incidence.parquet --areas data/${key}/areas.parquet --scores
        data/${key}/attribute_scores.parquet --samples data/${key}/samples.parquet
        --tricl-encoder data/${key}/tricl/encoder.pt
      # Step 1's artifacts and TriCL's encoder are read under finetune.joint.enabled only
      # (joint training); they are upstream of data/${key}/sft anyway
      deps:
        - data/${key}/sft
        - data/${key}/objects.parquet
        - data/${key}/hyperedges.parquet
        - data/${key}/incidence.parquet
        - data/${key}/areas.parquet
        - data/${key}/attribute_scores.parquet
        - data/${key}/samples.parquet
        - data/${key}/tricl/encoder.pt
        - conf/accelerate
        - gala_core/benchmarks/${key}
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/finetune.py
        - gala_core/planning/feature_cache.py
        - gala_core/planning/internvl.py
        - gala_core/planning/joint.py
        - gala_core/planning/records.py
        - gala_core/planning/tiny.py
        - gala_core/planning/train.py
        - gala_core/tricl/features.py
        - gala_core/tricl/instances.py
        - gala_core/tricl/knowledge.py
        - gala_core/tricl/layers.py
        - gala_core/tricl/losses.py
        - gala_core/tricl/models.py
        - gala_core/tricl/probe.py
        - gala_core/tricl/settings.py
        - gala_core/tricl/texts.py
        - gala_core/tricl/train.py
        - gala_core/tricl/views.py
        - stages/finetune.py
      params:
        - finetune
        - benchmarks.${key}.finetune
        - sft.target
        - benchmarks.${key}.root
      outs:
        - data/${key}/metrics/resources/finetune.json:
            cache: false
      # data/${key}/finetune/checkpoints/ (resume state, git-ignored) is deliberately not an out:
      # DVC must not delete it before a rerun, and its contents never decide a result.
        - data/${key}/finetune/model
        - data/${key}/metrics/finetune.json:
            cache: false
        - data/${key}/finetune/dvclive/metrics.json:
            cache: false
      plots:
        - data/${key}/finetune/dvclive/plots/metrics:
            x: step
            cache: false

  predict:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/predict.py --benchmark ${key} --sft data/${key}/sft --objects
        data/${key}/objects.parquet --model data/${key}/finetune/model --out
        data/${key}/predictions --resources data/${key}/metrics/resources/predict.json
        --hyperedges data/${key}/hyperedges.parquet --incidence data/${key}/incidence.parquet
        --areas data/${key}/areas.parquet --scores data/${key}/attribute_scores.parquet
        --samples data/${key}/samples.parquet
      # Step 1's other artifacts are read only for a planner trained jointly with TriCL
      deps:
        - data/${key}/sft
        - data/${key}/objects.parquet
        - data/${key}/hyperedges.parquet
        - data/${key}/incidence.parquet
        - data/${key}/areas.parquet
        - data/${key}/attribute_scores.parquet
        - data/${key}/samples.parquet
        - data/${key}/finetune/model
        - gala_core/benchmarks/${key}
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/data/taxonomy.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/evaluation/goals.py
        - gala_core/evaluation/grounding.py
        - gala_core/evaluation/intended.py
        - gala_core/evaluation/simulator.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/predict.py
        - gala_core/planning/decoding.py
        - gala_core/planning/feature_cache.py
        - gala_core/planning/internvl.py
        - gala_core/planning/joint.py
        - gala_core/planning/records.py
        - gala_core/planning/retrieval.py
        - gala_core/planning/tiny.py
        - gala_core/tricl/features.py
        - gala_core/tricl/instances.py
        - gala_core/tricl/knowledge.py
        - gala_core/tricl/layers.py
        - gala_core/tricl/losses.py
        - gala_core/tricl/models.py
        - gala_core/tricl/probe.py
        - gala_core/tricl/settings.py
        - gala_core/tricl/texts.py
        - gala_core/tricl/train.py
        - gala_core/tricl/views.py
        - stages/predict.py
      params:
        - planner
        - finetune
        - benchmarks.${key}.finetune
        - benchmarks.${key}.root
        - benchmarks.${key}.retrieval_query
        - benchmarks.${key}.executor
        - evaluate.simulator
        - evaluate.grounding_threshold
      outs:
        - data/${key}/predictions
        - data/${key}/metrics/resources/predict.json:
            cache: false

  fit-judge:
    foreach: ${human_labels}
    do:
      cmd: >-
        python stages/fit_judge.py --samples data/${key}/samples.parquet --out
        gala_core/resources/corr_judge.json --report data/${key}/metrics/fit_judge.json --resources data/${key}/metrics/resources/fit-judge.json
      deps:
        - data/${key}/samples.parquet
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/taxonomy.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/evaluation/goals.py
        - gala_core/evaluation/grounding.py
        - gala_core/evaluation/intended.py
        - gala_core/evaluation/judge.py
        - gala_core/evaluation/judge_fit.py
        - gala_core/evaluation/lcs.py
        - gala_core/evaluation/metrics.py
        - gala_core/evaluation/negatives.py
        - gala_core/evaluation/reference.py
        - gala_core/evaluation/reports.py
        - gala_core/evaluation/simulator.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/fit_judge.py
        - stages/fit_judge.py
      params:
        - evaluate.simulator
        - evaluate.lcs_threshold
        - evaluate.grounding_threshold
        - evaluate.judge_faithful_pass
        - evaluate.judge_fit
      outs:
        # committed (git keeps it): `gala evaluate` and evaluate@* load it in a fresh clone
        # without ActPlan-1K; persist: a refit that fails must not delete the shipped judge
        - gala_core/resources/corr_judge.json:
            cache: false
            persist: true
        - data/${key}/metrics/fit_judge.json:
            cache: false
        - data/${key}/metrics/resources/fit-judge.json:
            cache: false

  evaluate:
    foreach: ${benchmarks}
    do:
      cmd: >-
        python stages/evaluate.py --benchmark ${key} --samples data/${key}/samples.parquet
        --out data/${key}/eval --predictions data/${key}/predictions --part
        data/table1/${key}.json --headline data/${key}/metrics/headline.json
        --counterfactual-metrics data/${key}/metrics/counterfactual.json --tricl-metrics
        data/${key}/metrics/tricl.json --area-label-metrics
        data/${key}/metrics/area_label.json --resources data/${key}/metrics/resources/evaluate.json
      deps:
        - data/${key}/samples.parquet
        - data/${key}/predictions
        - gala_core/resources/corr_judge.json
        - data/${key}/metrics/counterfactual.json
        - data/${key}/metrics/tricl.json
        - data/${key}/metrics/area_label.json
        - gala_core/benchmarks/actplan1k/dataset.py
        - gala_core/benchmarks/registry.py
        - gala_core/benchmarks/${key}
        - gala_core/config.py
        - gala_core/data/bddl.py
        - gala_core/data/io.py
        - gala_core/data/plans.py
        - gala_core/data/taxonomy.py
        - gala_core/data/schema.py
        - gala_core/data/sources.py
        - gala_core/embeddings.py
        - gala_core/errors.py
        - gala_core/evaluation/goals.py
        - gala_core/evaluation/grounding.py
        - gala_core/evaluation/intended.py
        - gala_core/evaluation/judge.py
        - gala_core/evaluation/lcs.py
        - gala_core/evaluation/metrics.py
        - gala_core/evaluation/planner_rows.py
        - gala_core/evaluation/reference.py
        - gala_core/evaluation/reports.py
        - gala_core/evaluation/simulator.py
        - gala_core/evaluation/table1.py
        - gala_core/pipeline/common.py
        - gala_core/pipeline/evaluate.py
        - stages/evaluate.py
      params:
        - evaluate
        - finetune.backend
        - benchmarks.${key}.finetune
        - benchmarks.${key}.executor
      outs:
        - data/${key}/eval/samples
        - data/table1/${key}.json:
            cache: false
        - data/${key}/eval/table1.md:
            cache: false
        - data/${key}/eval/agreement.md:
            cache: false
        - data/${key}/eval/agreement.json:
            cache: false
        - data/${key}/eval/gold_failures.md:
            cache: false
        - data/${key}/eval/gold_failures.json:
            cache: false
        - data/${key}/eval/metrics.json:
            cache: false
        - data/${key}/eval/planner.json:
            cache: false
        - data/${key}/eval/verb_coverage.json:
            cache: false
        - data/${key}/metrics/resources/evaluate.json:
            cache: false
      metrics:
        - data/${key}/metrics/headline.json:
            cache: false
      plots:
        - data/${key}/eval/agreement_pairs.csv:
            template: confusion
            x: human
            y: judge
            title: Corr (the judge) vs human correctness labels
            cache: false

  report:
    cmd: >-
      python stages/report.py --parts data/table1 --out data/report --resources data/metrics/resources/report.json
    deps:
      - data/table1
      - gala_core/config.py
      - gala_core/data/io.py
      - gala_core/errors.py
      - gala_core/evaluation/table1.py
      - gala_core/pipeline/common.py
      - gala_core/pipeline/report.py
      - stages/report.py
    params:
      - benchmarks
    outs:
      - data/report/table1.md:
          cache: false
      - data/report/table1.json:
          cache: false
      - data/metrics/resources/report.json:
          cache: false

# Table 2 (`gala ablations run`): written from the finished experiments, not by a stage
plots:
  - data/report/table2_diffs.csv:
      template: bar_horizontal
      x: diff
      y: row
      title: Table 2, each row minus GaLa (val; columns of table2_diffs.csv give the interval)
  - data/report/table2.png

artifacts:
  planner:
    path: data/demo/finetune/model
    type: model
    desc: the fine-tuned planner of the generated households (finetune@demo; finetune.backend)
    labels: [gala, planner, step-3]
  corr-judge:
    path: gala_core/resources/corr_judge.json
    type: model
    desc: the Corr judge, fitted on ActPlan-1K's human labels (fit-judge@actplan1k)
    labels: [gala, evaluation, judge]
