"""``python -m training.bundle RUN_DIR NAME [--curves CSV ...]``: ship a zoo run as a bundled baseline.

The bundle is ``training/baselines/NAME``.

Copies the policy :class:`~training.callbacks.ReachCurveCallback` kept as best on its success-rate curve
(``best_reach_model.zip`` + ``best_reach_vecnormalize.pkl``; ``--final`` takes zoo's final model instead),
zoo's resolved ``config.yml``, ``args.yml`` and ``command.txt``, the run's ``reach_curve.csv`` and the
learning curves of every seed given with ``--curves`` (and their plot), so the bundle says exactly how it was
trained and how to train it again. :func:`training.agents.load_model` reads the result.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from training.agents import baselines_dir


def bundle(
    run_dir: Path, name: str, curves: list[Path], final: bool = False, root: Path | None = None
) -> Path:
    run_dir = Path(run_dir)
    meta = [p for p in run_dir.iterdir() if p.is_dir() and (p / "config.yml").is_file()]
    if len(meta) != 1:
        raise ValueError(f"{run_dir} is not a zoo run folder (no single <EnvName>/config.yml inside)")
    meta_dir = meta[0]
    if final:
        model, vec = run_dir / f"{meta_dir.name}.zip", meta_dir / "vecnormalize.pkl"
    else:
        model, vec = run_dir / "best_reach_model.zip", run_dir / "best_reach_vecnormalize.pkl"
    if not model.is_file():
        raise ValueError(f"no model {model}")
    out = (root or baselines_dir()) / name
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(model, out / "model.zip")
    if vec.is_file():
        shutil.copy(vec, out / "vecnormalize.pkl")
    for f in ("config.yml", "args.yml", "command.txt"):
        if (meta_dir / f).is_file():
            shutil.copy(meta_dir / f, out / f)
    if (run_dir / "reach_curve.csv").is_file():
        shutil.copy(run_dir / "reach_curve.csv", out / "reach_curve.csv")
    if curves:
        from training.plots import plot_reach_curves

        cdir = out / "curves"
        cdir.mkdir(exist_ok=True)
        for k, c in enumerate(curves):
            shutil.copy(c, cdir / f"seed{k}_{Path(c).parent.name}.csv")
        algo = name.split("-", 1)[0]
        plot_reach_curves({algo: sorted(cdir.glob("*.csv"))}, out / "learning_curve.png", title=name)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.bundle", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path, help="zoo run folder, e.g. logs/ppo/CFSR-RandomReach-v0_1")
    p.add_argument("name", help="bundle name, e.g. ppo-RandomReach-v0")
    p.add_argument("--curves", nargs="*", type=Path, default=[], help="reach_curve.csv of every seed")
    p.add_argument("--final", action="store_true", help="zoo's final model instead of the curve's best")
    args = p.parse_args(argv)
    try:
        print(bundle(args.run_dir, args.name, args.curves, args.final))
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
