# @package _global_
# ALFRED json_2.1.0 (this trimmed copy or the full release).
benchmarks:
  alfred:
    # relative to the repo root, or absolute
    root: ../shared/alfred
    prepare:
      seed: 0
      # The paper's L = {l_goal, l_1, ..., l_m}: true appends the annotation's step
      # instructions to the goal sentence. false (the goal sentence alone), decided on train: on
      # an activity-held-out part of train the tiny planner scores Exec / LCS / Corr 83.4 /
      # 0.228 / 0.8 % without them and 83.3 / 0.209 / 0.3 % with them
      # (results/alfred_step_instructions.json, measure/alfred_step_instructions.py);
      # valid_seen was not read.
      step_instructions: false
      # which turk annotation of a trial gives the task text (0 = the first; falls back to 0)
      annotation: 0
      max_per_split: 0          # 0: every instance; N: the first N of each split (tests)
    # DBSCAN eps in metres (AI2-THOR x, y, z). 0.5 chosen on train (one trial per scene): the
    # largest hyperedge holds 33 % of a scene's objects, 18 % are noise; 0.75 chains whole
    # counter runs.
    cluster_eps: 0.5
    # the ALFRED executor (gala_core/benchmarks/alfred/executor.py); corr is the task type's goal
    executor:
      reach: anywhere        # objects pickable from anywhere | nearby (within reach_radius)
      reach_radius: 1.5      # metres: AI2-THOR's interaction distance
      implicit_open: true    # high-level actions open / close receptacles (ALFRED); false: ALFWorld
      check_affordances: true
    # the retrieval baseline's query: goal = the goal sentence alone (step instructions lower
    # its LCS and Corr: docs/benchmarks/alfred.md), task = the whole task text L
    retrieval_query: goal
    # its own values of the shared tricl / finetune settings (config.BENCHMARK_OVERRIDES): a
    # TriCL epoch over the 2,435 train instances takes about 100 s on 2 shared cores, so the
    # default 100 would take hours; the tiny planner trains in batches of 64 (per-step overhead
    # dominates on 2 cores at 16)
    tricl: {epochs: 2}
    # the schedule, chosen on train (measure/alfred_finetune_schedule.py; two activity-grouped
    # folds, greedy; rule: the cheapest candidate within 1 point of the reference's out-of-fold
    # Exec and Corr and no lower LCS). Round 2 (ff7a334, results/
    # alfred_finetune_schedule_ff7a334.json): no dropout and half the FFN, 98.9 / 0.683 / 52.7
    # against 99.1 / 0.682 / 52.9 with dropout 0.1 and 4x, 172 CPU s a full train against 300;
    # 12 epochs at lr 0.002 lost Corr (47.1). Round 3 (3f64fd2, results/
    # alfred_finetune_schedule_3f64fd2.json): the rule picked 12 epochs at lr 0.004 (99.2 / 0.685 /
    # 53.3 against round 2's 98.9 / 0.683 / 52.7 rerun, 468 steps against 585), but on val it
    # fell below the issue's floor of 99.7 / 0.735 / 64.5 greedy on Exec (99.3 / 0.745 / 67.8
    # against 99.9 / 0.740 / 69.0; results/alfred_dag_e12lr4.json, the DAG at the clean
    # 8193dc4), so round 2's schedule stays; lr 0.003 lost LCS (0.677) on train, 10 epochs Corr
    # (43.3 in its first fold). Round 4 (988106a, results/alfred_finetune_schedule.json, the
    # packed memory): the rule kept this schedule (99.0 / 0.683 / 53.0); bucket: grid lost Corr
    # (48.1), a 1x FFN (50.4) and d_model 112 (50.1) lost Corr and LCS. Round 5 (ba62425,
    # results/alfred_finetune_schedule_ba62425.json, the rule on the means of seeds 0-2: one
    # seed moved this schedule's Corr 3.4 points): 13 epochs at lr 0.003 won on train (99.0 /
    # 0.684 / 53.2 against 99.0 / 0.679 / 51.6), but its val greedy Exec is 99.5, under the
    # floor of 99.7 (results/alfred_val_e13lr3_059c5c6.json; this schedule's 99.9 / 0.750 /
    # 70.7 in results/alfred_val_today_059c5c6.json), so this one stays. Round 6 (a3769b9,
    # results/alfred_finetune_schedule_a3769b9.json, seeds 0-2): a 1x FFN, d_model 112 or 96
    # and one encoder layer kept Corr within the point (50.6-51.6 against 51.6) but not LCS
    # (0.672-0.677 against 0.679); round 7 (618ca42, results/
    # alfred_finetune_schedule_618ca42.json, seeds 3-5, LCS slack 0.005 set beforehand): they
    # lost 0.006-0.007. Two threads: the same bytes at every rerun with two threads (not the
    # bytes of one thread)
    finetune: {epochs: 15, lr: 0.002, global_batch_size: 64, per_device_batch_size: 64,
               bucket: encoder, num_threads: 2, tiny: {dropout: 0.0, ffn_mult: 2}}
