"""The layers point one way: every import of the package, at module level or inside a function, goes down.

Layers, lowest first (a module may import its own layer or lower):

0. facts and pure logic: config, experiments, geometry, kernels, state, snapshot, ego, net, fault, seeds, ...
1. the simulation: scenario, drivers, episode, reward, observation, render, sim, traffic, world, batch, safety
2. the envs and what runs them: env, vector, rollout, ceiling, fingerprint, golden, actor, policies, sb3, vec
3. baselines and the prediction library
4. evaluation (policies by spec, runner, reports, the recorder)
5. the applications: the ``densesumo`` command, the demo, ``training/``

One exception is allowed and named: the ``densesumo`` command dispatches ``train`` and ``plot-training`` to
``training/`` by module name (``cli.COMMANDS``), the only way the library reaches the training scripts.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYERS = {
    0: ("densesumo", "errors", "stats", "atomic", "seeds", "provenance", "config", "experiments", "geometry",
        "kernels", "state", "snapshot", "fault", "ego", "net", "paths"),
    1: ("scenario", "drivers", "episode", "reward", "observation", "render", "sim", "traffic", "world", "batch",
        "safety"),
    2: ("env", "vector", "rollout", "ceiling", "fingerprint", "golden", "actor", "policies", "sb3", "vec"),
}
ALLOWED_UP = {("densesumo.cli", "training.train"), ("densesumo.cli", "training.plot")}


def modules() -> dict[str, Path]:
    out = {}
    for p in [*ROOT.glob("densesumo/**/*.py"), *ROOT.glob("training/*.py")]:
        name = ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        out[name] = p
    return out


def layer(name: str) -> int:
    if name.startswith("training"):
        return 5
    short = name.removeprefix("densesumo.") if name != "densesumo" else name
    for k, names in LAYERS.items():
        if short in names:
            return k
    if short.startswith(("baselines", "prediction")):
        return 3
    if short.startswith("evaluation"):
        return 4
    if short in ("cli", "demo", "__main__"):
        return 5
    raise AssertionError(f"{name}: no layer; add it to tests/test_layers.py")


def imports(path: Path, known: set[str]) -> set[str]:
    """The package's modules that ``path`` imports anywhere in it, also by name (``importlib`` strings)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in known:
            names = [node.value]
        for n in names:
            if n in known:
                found.add(n)
                break
    return found


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {m: imports(p, known) - {m} for m, p in mods.items()}


def test_every_module_has_a_layer_and_imports_only_down():
    g = graph()
    up = sorted((a, b) for a, deps in g.items() for b in deps if layer(b) > layer(a))
    assert [e for e in up if e not in ALLOWED_UP] == []
    assert set(up) <= ALLOWED_UP


def test_no_circles():
    g = graph()

    def reach(a):
        seen, todo = set(), [a]
        while todo:
            for b in g.get(todo.pop(), ()):
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
        return seen

    assert [m for m in g if m in reach(m)] == []


def test_the_library_never_imports_tools_and_the_env_never_evaluation():
    g = graph()
    for m, p in modules().items():
        if not m.startswith("densesumo"):
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith(("tools", "training")) or m == "densesumo.cli", (m, node.module)
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith(("tools", "training")) for a in node.names), m
    assert not any(d.startswith(("densesumo.evaluation", "densesumo.baselines", "densesumo.prediction"))
                   for d in g["densesumo.env"])
    assert not any(d.startswith("densesumo.evaluation") for m, deps in g.items()
                   if m.startswith("densesumo.prediction") for d in deps)
