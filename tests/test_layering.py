"""The core is independent of its users: ``cfsr_gym`` imports neither ``planners`` nor ``training``."""

from __future__ import annotations

import subprocess
import sys


def test_core_imports_neither_planners_nor_training():
    code = (
        "import sys, gymnasium as gym, cfsr_gym, cfsr_gym.bench, cfsr_gym.envs.render, cfsr_gym.envs.replay\n"
        "env = gym.make('CFSR/ReachObstacle-v0'); env.reset(seed=0); env.step(env.action_space.sample())\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'planners', 'training'}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def _import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports, from every import statement in its source (module level,
    inside functions and under ``TYPE_CHECKING`` alike: a lazy import is still a dependency)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    files = {}
    for pkg in ("cfsr_gym", "planners", "training"):
        for f in (root / pkg).rglob("*.py"):
            name = ".".join(f.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
            files[name] = f
    graph: dict[str, set[str]] = {m: set() for m in files}
    for mod, f in files.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [f"{node.module}.{a.name}" for a in node.names]
                targets = [n if n in files else node.module for n in names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            graph[mod].update(t for t in targets if t in files and t != mod)
    return graph


def test_no_import_cycles():
    """The package's modules form a DAG: no module imports (directly or through others) one that imports
    it back, lazily or not."""
    from graphlib import CycleError, TopologicalSorter

    graph = _import_graph()
    assert "cfsr_gym.collision.scene" in graph and "training.evaluate" in graph  # the walk found them
    assert "cfsr_gym.collision.shapes" in graph["cfsr_gym.dynamics"]
    try:
        list(TopologicalSorter(graph).static_order())
    except CycleError as exc:
        raise AssertionError(f"import cycle: {' -> '.join(exc.args[1])}") from None


def test_collision_never_imports_dynamics():
    graph = _import_graph()
    for mod, deps in graph.items():
        if mod.startswith("cfsr_gym.collision"):
            assert "cfsr_gym.dynamics" not in deps, mod


def test_one_episode_loop():
    """One function named ``run_episode`` in the package (the loop every caller runs); the planner's and the
    evaluation's loggers around it have their own names."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    defs = [
        f"{f.relative_to(root)}:{node.name}"
        for pkg in ("cfsr_gym", "planners", "training")
        for f in (root / pkg).rglob("*.py")
        for node in ast.walk(ast.parse(f.read_text()))
        if isinstance(node, ast.FunctionDef) and node.name == "run_episode"
    ]
    assert defs == ["cfsr_gym/episode.py:run_episode"], defs


def test_env_step_reads_as_its_phases():
    """``CFSREnv.step`` is a short sequence of named phases (action, closed loop, status, reward,
    observation, info), at most 25 lines."""
    import ast
    import inspect
    import textwrap

    from cfsr_gym.envs.cfsr_env import CFSREnv

    fn = ast.parse(textwrap.dedent(inspect.getsource(CFSREnv.step))).body[0]
    assert fn.end_lineno - fn.lineno + 1 <= 25
    called = {
        n.func.attr for n in ast.walk(fn) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
    }
    assert {"_advance", "_status", "_reward_terms", "_get_obs", "_step_info"} <= called
