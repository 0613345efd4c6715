# A residual student on the navigation prior, CFSR/ReachBlocked-v0 (stopped during round 2's labelling).
command: cfsr-distill --env CFSR/ReachBlocked-v0 --seed 0 -n 30000 --iterations 2 --student linear
  --residual-scale 2 --prior navigation --workers 1 -o dnav/blocked
train_seeds: 100000-100121 (122 planner episodes, 20,040 labels after round 1)
validation_seeds: 20000-20009
result: >-
  Validation safe success 0.00 after rounds 0 and 1 (every episode collided; the planner 1.00 and the
  navigation prior alone 20/20 on 20000-20019). Why, measured on this dataset (a fifth of the tasks held
  out): the prior's action is as far from the planner's label as a zero action is (mean squared error
  0.19 against 0.18 per action coordinate), so the residual target is mostly minus the prior, a nonlinear
  function of the state that a linear map cannot cancel; a ridge fit of the label itself from the
  observation is at 2.2e-4 (the label is nearly the previous action), and adding the prior's action as an
  input does not lower it (2.2e-4). Two controllers that both avoid, in different ways.
  Stopped to give the core to PPO-Lagrangian on the same prior.
