"""Larger validation diagnosis: the shipped distilled bundle on ENV over seeds; per failure: d, weights at first bad step."""

import json
import sys
import time

import gymnasium as gym
import numpy as np

import cfsr_gym  # noqa
from training.agents import load_bundled
from training.residual import HandoverAgent, handover_weight

env_id = sys.argv[1]
seeds = range(int(sys.argv[2]), int(sys.argv[3]))
mode = sys.argv[4] if len(sys.argv) > 4 else "shipped"
env = gym.make(env_id)
lay = env.unwrapped.layout.slices
n_safe = 0
res = []
for s in seeds:
    obs, info = env.reset(seed=s)
    agent = load_bundled("distilled", env_id=env_id, env=env)
    if mode.startswith("handover"):  # handover0.2 or handover0.2+shield: wrap a plain student
        r = float(mode[8:].split("+")[0])
        sh = ("navigation", (0.11, 0.14)) if mode.endswith("+shield") else (None,)
        agent = HandoverAgent(agent, env, r, "greedy", *sh)
    start = True
    first = None
    ct = 0
    n = 0
    breach = False
    while True:
        d = float(obs[lay["distance"]][0])
        c = obs[lay["clearance"]]
        t0 = time.perf_counter()
        a, _ = agent.predict(obs, episode_start=np.array([start]))
        ct += time.perf_counter() - t0
        n += 1
        start = False
        obs, r, term, trunc, info = env.step(a)
        bad = info["keepout_breach"] or info["is_collision"]
        breach |= bool(info["keepout_breach"])
        if bad and first is None:
            first = dict(
                step=n,
                d=round(d, 3),
                w_h=round(handover_weight(d, 0.2), 2),
                cmin_obs=round(float(c.min()), 3),
                body=int(np.argmin(c)),
                coll=bool(info["is_collision"]),
                pairs=str(info.get("colliding_pairs"))[:80],
            )
        if term or trunc:
            break
    safe = bool(info["is_success"]) and not breach and not bool(info["is_collision"])
    n_safe += safe
    res.append(1e3 * ct / n)
    if not safe:
        print(
            json.dumps(dict(seed=s, succ=bool(info["is_success"]), d_final=round(info["d"], 4), first=first)),
            flush=True,
        )
print(
    "SUMMARY", env_id, mode, "safe", n_safe, "/", len(seeds), "ms", round(float(np.mean(res)), 3), flush=True
)
