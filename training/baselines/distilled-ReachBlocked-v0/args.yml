algo: ppo
env: CFSR/ReachBlocked-v0
round: 1
labels: 187168
episodes: 405
train_seeds: 100000-100404
bc_loss: 0.00021112233598267547
student: linear
prior: greedy
command: cfsr-distill --env CFSR/ReachBlocked-v0 --student linear --handover 0.2 -n
  227000 --iterations 2 --n-val 20 --workers 2 -o blocked
