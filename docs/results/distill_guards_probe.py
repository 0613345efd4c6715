"""The distilled students with and without their guards (docs/results/distill_guards_choice.txt).

    python docs/results/distill_guards_probe.py ENV FIRST_SEED END_SEED [MODE]

MODE: ``student`` (the student alone), ``handoverR`` (handed to the greedy reach at R m), ``handoverR+shield``
(and the navigation shield over 0.11-0.14 m), or ``shipped`` (the bundle as it loads, the default); a
``+fallback`` suffix adds the navigation fallback at its default stall test (shipped bundles that carry one
already run it). The summary counts the episodes in which the fallback took over. Each
failure prints its first keep-out or collision step: d there, the smallest observed body clearance (the target
counts for every body but the EE link), that body's index and the colliding pairs.
"""

import json
import sys
import time

import gymnasium as gym
import numpy as np

import cfsr_gym  # noqa: F401
from training.agents import load_bundled
from training.residual import HandoverAgent


def agent_for(mode: str, env, env_id: str):
    shipped = load_bundled("distilled", env_id=env_id, env=env)
    mode, fallback = mode.removesuffix("+fallback"), mode.endswith("+fallback")
    student = shipped.policy if isinstance(shipped, HandoverAgent) else shipped
    if mode == "shipped" and not fallback:
        return shipped
    if mode == "shipped":
        radius, prior = shipped.radius, shipped.prior_name
        shield, band = shipped.shield_name, shipped.shield_band
    elif mode == "student":
        return student
    else:
        radius, prior = float(mode[len("handover") :].split("+")[0]), "greedy"
        shield, band = ("navigation", (0.11, 0.14)) if mode.endswith("+shield") else (None, (0.11, 0.14))
    return HandoverAgent(student, env, radius, prior, shield, band, "navigation" if fallback else None)


def main() -> None:
    env_id, first_seed, end_seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    mode = sys.argv[4] if len(sys.argv) > 4 else "shipped"
    env = gym.make(env_id)
    lay = env.unwrapped.layout.slices
    n_safe, ms, n_fallback = 0, [], 0
    for seed in range(first_seed, end_seed):
        obs, info = env.reset(seed=seed)
        agent = agent_for(mode, env, env_id)
        start, first, wall, n, breach = True, None, 0.0, 0, False
        while True:
            d, c = float(obs[lay["distance"]][0]), obs[lay["clearance"]]
            t0 = time.perf_counter()
            a, _ = agent.predict(obs, episode_start=np.array([start]))
            wall += time.perf_counter() - t0
            n, start = n + 1, False
            obs, _, term, trunc, info = env.step(a)
            breach |= bool(info["keepout_breach"])
            if (info["keepout_breach"] or info["is_collision"]) and first is None:
                first = {
                    "step": n,
                    "d": round(d, 3),
                    "cmin_obs": round(float(c.min()), 3),
                    "body": int(np.argmin(c)),
                    "coll": bool(info["is_collision"]),
                    "pairs": str(info.get("colliding_pairs"))[:80],
                }
            if term or trunc:
                break
        safe = bool(info["is_success"]) and not breach and not bool(info["is_collision"])
        n_safe += safe
        took_over = bool(getattr(agent, "fallen_back", False))
        n_fallback += took_over
        ms.append(1e3 * wall / n)
        if not safe:
            row = {
                "seed": seed,
                "succ": bool(info["is_success"]),
                "d_final": round(info["d"], 4),
                "fallback": took_over,
                "first": first,
            }
            print(json.dumps(row), flush=True)
    n_tasks = end_seed - first_seed
    print(
        "SUMMARY",
        env_id,
        mode,
        "safe",
        n_safe,
        "/",
        n_tasks,
        "fallback",
        n_fallback,
        "ms",
        round(float(np.mean(ms)), 3),
        flush=True,
    )


if __name__ == "__main__":
    main()
