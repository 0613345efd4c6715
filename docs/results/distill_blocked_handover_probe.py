"""The probe behind docs/results/distill_blocked_handover_choice.txt: a distilled student on
CFSR/ReachBlocked-v0 with its final approach blended into a prior, the rule of
training.residual.handover_weight (here in float64; HandoverAgent sends the same blend in float32).

    python docs/results/distill_blocked_handover_probe.py MODEL.zip RADIUS greedy|navigation FIRST END

RADIUS 0: the student alone. One line per episode (steps, success, breach, colliding pairs, final d, least
obstacle clearance), then the summary.
"""

import sys

import gymnasium as gym
import numpy as np

import cfsr_gym  # noqa: F401
from training.agents import load_model
from training.greedy import GreedyReachAgent, NavigationReachAgent


def main() -> None:
    model, radius, prior = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    seeds = range(int(sys.argv[4]), int(sys.argv[5]))
    env = gym.make("CFSR/ReachBlocked-v0")
    student = load_model(model, env=env)
    pr = (GreedyReachAgent if prior == "greedy" else NavigationReachAgent)(env)
    dsl = env.unwrapped.layout.slices["distance"]
    rows = []
    for s in seeds:
        o, _ = env.reset(seed=s)
        done, k, breach, start, minc, info = False, 0, False, True, 9.0, {}
        while not done:
            d = float(o[dsl][0])
            w = min(1.0, max(0.0, (d - radius / 2) / (radius / 2))) if radius > 0 else 1.0
            p, _ = pr.predict(o, episode_start=start)
            start = False
            a = p if w == 0 else (w * student.predict(o)[0] + (1 - w) * p)
            o, _, term, trunc, info = env.step(a)
            k += 1
            done = term or trunc
            breach |= info["keepout_breach"]
            minc = min(minc, info["min_obstacle_clearance"])
        rows.append((info["is_success"] and not breach, info["is_collision"], breach))
        print(s, k, "succ", info["is_success"], "breach", breach, "coll", info["colliding_pairs"],
              "d", round(info["d"], 3), "minclear", round(minc, 3), flush=True)  # fmt: skip
    safe, coll, br = (np.mean([r[i] for r in rows]) for i in range(3))
    print("SUMMARY", sys.argv[1:], "safe", safe, "coll", coll, "breach", br)


if __name__ == "__main__":
    main()
