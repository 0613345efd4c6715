command: cfsr-distill --env CFSR/ReachBlocked-v0 --student linear --handover 0.2 -n
  227000 --iterations 2 --n-val 20 --workers 2 -o blocked
algo: distilled
env: CFSR/ReachBlocked-v0
seed: 0
student: linear
handover_radius: 0.2
handover_prior: greedy
labels: 187168
rounds: 2
train_seeds: 100000-100404
validation_seeds: 20000-20019
picked_at:
  round: 1
  row:
    round: '1'
    agent: distilled
    beta: '0.5'
    labels: '187168'
    episodes: '405'
    n_val: '20'
    safe_success: '0.95'
    success: '1.0'
    collision: '0.0'
    keepout_breach: '0.05'
    cost_mean: '3.75'
    fuel_kg_mean: '0.031690063091463494'
    final_d_median_m: '0.004935696643769352'
    compute_ms_mean: '0.30872795506502293'
    bc_loss: '0.000211'
    heldout_mse: '0.000233'
    copy_mse: '0.000248'
    wall_s: '420.9'
notes: 'Linear student (--student linear, closed-form ridge) by DAgger on the planner,
  handing the final approach to the greedy reach (--handover 0.2: fully inside 0.1
  m, blended between 0.1 and 0.2 m). The dataset is a chain of runs (docs/results/distill_blocked_handover.sh,
  as they ran): the planner''s 49,326 labels on training seeds 100000-100114 (an MLP
  run, docs/results/distill_blocked.yml), one DAgger round of a linear student without
  handover (to 81,007 labels, docs/results/distill_blocked_linear.yml), two more (to
  147,105 labels, seeds to 100317; validation safe success 0.00 and 0.35 alone, docs/results/distill_blocked_linear2_curve.csv),
  then this folder: round 0 refitted that dataset where the student acts (d > 0.1
  m), rounds 1-2 flew the student with the handover (+40k labels each, beta 0.5 and
  0.25). Validation safe success by round 0.90, 0.95, 0.90 (the planner 1.00 on seeds
  20000-20019); picked: round 1.'
shield:
  prior: navigation
  band_m:
  - 0.11
  - 0.14
added_at_bundling:
- shield:
    prior: navigation
    band_m:
    - 0.11
    - 0.14
  note: the student's weights are as distilled
  command: python -m training.bundle training/baselines/distilled-ReachBlocked-v0
    distilled-ReachBlocked-v0 --shield navigation --shield-band 0.11 0.14
- fallback:
    prior: navigation
    window_steps: 100
    progress_m: 0.01
  note: the student's weights are as distilled
  command: python -m training.bundle training/baselines/distilled-ReachBlocked-v0
    distilled-ReachBlocked-v0 --fallback navigation
fallback:
  prior: navigation
  window_steps: 100
  progress_m: 0.01
