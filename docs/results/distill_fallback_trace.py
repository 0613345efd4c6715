"""The observed EE-to-grasp distance at every step of the shipped distilled bundle's episodes, for choosing
the stall fallback's test (docs/results/distill_fallback_choice.txt).

    python docs/results/distill_fallback_trace.py ENV FIRST_SEED END_SEED OUT.npz

OUT holds, per seed, the distances (``"<seed>"``) and ``"<seed>_meta"`` = [safe, collision, breach, final d,
steps]; failures are printed as they come. Run it on the bundle as it was before the fallback.
"""

import sys

import gymnasium as gym
import numpy as np

import cfsr_gym  # noqa: F401
from training.agents import load_bundled


def main() -> None:
    env_id, first, end, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    env = gym.make(env_id)
    d_slice = env.unwrapped.layout.slices["distance"]
    res = {}
    for seed in range(first, end):
        obs, _ = env.reset(seed=seed)
        agent = load_bundled("distilled", env_id=env_id, env=env)
        dist, start, breach = [], True, False
        while True:
            dist.append(float(obs[d_slice][0]))
            a, _ = agent.predict(obs, episode_start=np.array([start]))
            start = False
            obs, _, term, trunc, info = env.step(a)
            breach |= bool(info["keepout_breach"])
            if term or trunc:
                break
        safe = bool(info["is_success"]) and not breach and not bool(info["is_collision"])
        res[str(seed)] = np.array(dist)
        meta = [safe, info["is_collision"], breach, info["d"], len(dist)]
        res[f"{seed}_meta"] = np.array(meta, dtype=float)
        if not safe:
            print(seed, "collision", info["is_collision"], "breach", breach, "d", round(info["d"], 3))
    np.savez(out, **res)


if __name__ == "__main__":
    main()
