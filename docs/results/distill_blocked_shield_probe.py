"""(python docs/results/distill_blocked_shield_probe.py LO HI FIRST_SEED END_SEED)
Validation sweep of the shield band on the shipped distilled ReachBlocked student (seeds given)."""

import json
import sys
import time

import gymnasium as gym
import numpy as np

import cfsr_gym  # noqa
from training.agents import load_bundled
from training.residual import HandoverAgent

lo, hi = float(sys.argv[1]), float(sys.argv[2])
seeds = range(int(sys.argv[3]), int(sys.argv[4]))
env = gym.make("CFSR/ReachBlocked-v0")
res = []
for s in seeds:
    obs, info = env.reset(seed=s)
    base = load_bundled("distilled", env_id="CFSR/ReachBlocked-v0", env=env)
    # the student and its handover as shipped then (no fallback yet); the shield (lo, hi), or none at hi = 0
    shield = ("navigation", (lo, hi)) if hi > 0 else (None,)
    agent = HandoverAgent(base.policy, env, base.radius, base.prior_name, *shield)
    start = True
    breach = False
    ct = 0.0
    n = 0
    while True:
        t0 = time.perf_counter()
        a, _ = agent.predict(obs, episode_start=np.array([start]))
        start = False
        ct += time.perf_counter() - t0
        n += 1
        obs, r, term, trunc, info = env.step(a)
        breach |= bool(info["keepout_breach"])
        if term or trunc:
            break
    safe = bool(info["is_success"]) and not breach and not bool(info["is_collision"])
    res.append(
        dict(
            seed=s,
            safe=safe,
            succ=bool(info["is_success"]),
            breach=breach,
            n=n,
            ms=1e3 * ct / n,
            fuel=info["fuel_used"],
            d=info["d"],
        )
    )
    print(json.dumps(res[-1]), flush=True)
print(
    "SUMMARY",
    lo,
    hi,
    "safe",
    sum(r["safe"] for r in res),
    "/",
    len(res),
    "breach",
    sum(r["breach"] for r in res),
    "ms",
    round(np.mean([r["ms"] for r in res]), 3),
    "fuel",
    round(np.mean([r["fuel"] for r in res]), 4),
    "steps",
    np.mean([r["n"] for r in res]),
)
