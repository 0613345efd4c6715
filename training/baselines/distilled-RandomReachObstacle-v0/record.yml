command: cfsr-distill --env CFSR/RandomReachObstacle-v0 --student linear -n 120000
  --iterations 3 --n-val 20 --workers 1 -o dlin/obstacle
algo: distilled
env: CFSR/RandomReachObstacle-v0
seed: 0
student: linear
labels: 120287
rounds: 4
train_seeds: 100000-100289
validation_seeds: 20000-20019
picked_at:
  round: 3
  row:
    round: '3'
    agent: distilled
    beta: '0.125'
    labels: '120287'
    episodes: '290'
    n_val: '20'
    safe_success: '0.9'
    success: '0.9'
    collision: '0.1'
    keepout_breach: '0.05'
    cost_mean: '1.05'
    fuel_kg_mean: '0.010066048574832514'
    final_d_median_m: '0.004777884707639223'
    compute_ms_mean: '0.35653931645124526'
    bc_loss: '0.00033'
    heldout_mse: '0.00042'
    copy_mse: '0.00049'
    wall_s: '1516.5'
notes: 'Linear student (--student linear, closed-form ridge) by DAgger on the planner.
  The dataset''s first 60,495 labels (rounds 0-4, training seeds 100000-100125) are
  those of the MLP-student run of docs/results/distill_obstacle.yml (cfsr-distill
  --env CFSR/RandomReachObstacle-v0 -n 60000 --iterations 4 --workers 2; its dataset
  predates the stored greedy prior, which was filled with zeros, unused by this non-residual
  student), copied into a new folder; there this student ran rounds 0-1 with -n 80000
  --iterations 1 and rounds 2-3 with the recorded command (-n 120000 --iterations
  3), one worker. Rounds 0-3 here: validation safe success 0.15, 0.85, 0.80, 0.90
  (the planner 0.95 on the same seeds 20000-20019); picked: round 3.'
handover_radius: 0.2
handover_prior: greedy
shield:
  prior: navigation
  band_m:
  - 0.11
  - 0.14
added_at_bundling:
- handover:
    radius_m: 0.2
    prior: greedy
  shield:
    prior: navigation
    band_m:
    - 0.11
    - 0.14
  note: the student's weights are as distilled
  command: python -m training.bundle training/baselines/distilled-RandomReachObstacle-v0
    distilled-RandomReachObstacle-v0 --handover 0.2 --shield navigation --shield-band
    0.11 0.14
- fallback:
    prior: navigation
    window_steps: 100
    progress_m: 0.01
  note: the student's weights are as distilled
  command: python -m training.bundle training/baselines/distilled-RandomReachObstacle-v0
    distilled-RandomReachObstacle-v0 --fallback navigation
fallback:
  prior: navigation
  window_steps: 100
  progress_m: 0.01
