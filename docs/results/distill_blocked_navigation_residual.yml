# A residual student on the navigation prior, CFSR/ReachBlocked-v0 (stopped during round 2's labelling).
command: cfsr-distill --env CFSR/ReachBlocked-v0 --seed 0 -n 30000 --iterations 2 --student linear
  --residual-scale 2 --prior navigation --workers 1 -o dnav/blocked
train_seeds: 100000-100121 (122 planner episodes, 20,040 labels after round 1)
validation_seeds: 20000-20009
result: >-
  Validation safe success 0.00 after rounds 0 and 1 (every episode collided; the planner 1.00 and the
  navigation prior alone 20/20 on 20000-20019). The planner's commands differ from the prior's by a large,
  route-dependent correction (it flies the base; the prior mostly the arm), which a linear map of the
  observation does not carry to unseen tasks; a ridge fit that stays near the prior would be the prior.
  Stopped to give the core to PPO-Lagrangian on the same prior.
