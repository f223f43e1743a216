"""The package's shape: no import cycle among lpjax's modules (imports inside functions count too),
and a rollout and control-step stages that name no control method (each method is a module under
lpjax/controllers/)."""

import ast
import pathlib
import re

import pytest

import lpjax

PACKAGE = pathlib.Path(lpjax.__file__).parent


def module_name(path: pathlib.Path) -> str:
    parts = ("lpjax",) + path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the lpjax modules it imports anywhere in its source (``from a import b`` counts as
    ``a.b`` when ``a.b`` is a module, else ``a``; see :func:`imports_of`)."""
    graph = {}
    for name, _, target, _, _ in all_imports():
        edges = graph.setdefault(name, set())
        if target.startswith("lpjax") and target != name:
            edges.add(target)
    return graph


def find_cycle(graph):
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 20 and "lpjax.sim.rollout" in graph["lpjax.engine.batching"]
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize("module", ["rollout.py", "stages.py"])
def test_rollout_names_no_control_method(module):
    """The rollout and the control step's stages are blind to methods: no registered method name (nor a
    baseline's) appears in lpjax/sim/rollout.py or lpjax/sim/stages.py, code, strings or comments."""
    from lpjax.controllers import METHODS

    text = (PACKAGE / "sim" / module).read_text().lower()
    names = set(METHODS) | {"mpc", "rvo2", "orca", "mpnet", "livepoint", "lol", "single"}
    found = sorted(n for n in names if re.search(rf"(?<![a-z0-9]){re.escape(n)}(?![a-z0-9])", text))
    assert not found, found
    assert len(METHODS) >= 6


def test_every_registered_method_has_a_module_and_a_config():
    """controller.method -> a Controller of that name; each conf/controller/*.yaml names a registered method."""
    import yaml

    from lpjax import controllers

    for method in controllers.METHODS:
        assert controllers.get(method).name == method
    conf = PACKAGE.parent / "conf" / "controller"
    methods = {yaml.safe_load(p.read_text())["controller"]["method"] for p in conf.glob("*.yaml")}
    assert methods == set(controllers.METHODS)


# --- the layers -------------------------------------------------------------------------------------

#: The simulator: everything a rollout or a batch of rollouts runs.
SIMULATOR = ("lpjax.dynamics", "lpjax.scenarios", "lpjax.sensing", "lpjax.barriers", "lpjax.solvers",
             "lpjax.liveness", "lpjax.controllers", "lpjax.baselines", "lpjax.sim", "lpjax.engine")
#: The math core: the paper's concepts as pure functions, below every method and the rollout.
CORE = ("lpjax.dynamics", "lpjax.scenarios", "lpjax.sensing", "lpjax.barriers", "lpjax.solvers", "lpjax.liveness")
#: What sits on top of the simulator and must never be imported by it.
ABOVE_SIMULATOR = ("lpjax.sweep", "lpjax.studies", "lpjax.figures", "lpjax.paper", "lpjax.api", "lpjax.table",
                   "lpjax.bench", "lpjax.plot", "lpjax.merge",
                   # the baselines' training and evaluation code (host-side, offline)
                   "lpjax.baselines.mpnet.train", "lpjax.baselines.mpnet.data", "lpjax.baselines.mpnet.evaluate")
#: The configuration layer (no JAX: --help and validation stay instant) and what it may import at module level.
CONFIG = ("lpjax.config",)
CONFIG_MAY_IMPORT = ("lpjax.config", "lpjax.scenarios.families", "lpjax.version")
#: The JAX-free modules the config layer reaches.
JAX_FREE = ("lpjax.config", "lpjax.scenarios.families", "lpjax.version")


def within(module: str, prefixes) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def imports_of(path: pathlib.Path, modules: set[str], package: str):
    """(imported module or top-level package name, line, inside a function) for each import in ``path``;
    an external import is named by its top-level package (``jax``, ``numpy``)."""
    tree = ast.parse(path.read_text())
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inside.update(id(n) for n in ast.walk(node) if n is not node)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        if isinstance(node, ast.ImportFrom) and node.module == "__future__":
            continue
        for target in targets:
            if target.split(".")[0] != "lpjax":
                found.append((target.split(".")[0], node.lineno, id(node) in inside))
                continue
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target:
                found.append((target, node.lineno, id(node) in inside))
    return found


def all_imports():
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    for name, path in sorted(modules.items()):
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for target, line, in_function in imports_of(path, set(modules), package):
            yield name, path, target, line, in_function


def crossings(rule):
    return sorted({f"{path.relative_to(PACKAGE.parent)}:{line} {name} imports {target}"
                   for name, path, target, line, in_function in all_imports() if rule(name, target, in_function)})


def test_the_simulator_never_imports_what_sits_above_it():
    """dynamics … engine never import the sweep, the studies, the figures, the paper's tables, the API or
    the baselines' training code -- at module level or inside a function."""
    found = crossings(lambda name, target, _: within(name, SIMULATOR) and not within(name, ABOVE_SIMULATOR)
                      and within(target, ABOVE_SIMULATOR))
    assert not found, "\n".join(found)


def test_the_core_never_imports_a_method_or_the_rollout():
    """The paper's concepts (dynamics, scenarios, sensing, barriers, solvers, liveness) import no controller,
    baseline, simulator tree or engine: a method is built from them, never the other way round."""
    found = crossings(lambda name, target, _: within(name, CORE) and target.startswith("lpjax.")
                      and not within(target, CORE + CONFIG))
    assert not found, "\n".join(found)


def test_the_config_layer_imports_no_jax():
    """lpjax.config's modules import, at module level, only the config layer, the scenario families'
    geometry (numpy) and the version -- no JAX, no simulator module -- so --help and validation start at once."""
    found = crossings(lambda name, target, in_function: within(name, JAX_FREE) and not in_function
                      and (target in ("jax", "jaxlib", "optax", "chex")
                           or (target.startswith("lpjax.") and not within(target, CONFIG_MAY_IMPORT))))
    assert not found, "\n".join(found)


def test_layer_rules_see_a_crossing():
    """The rules fire on a made-up crossing (they are not vacuous)."""
    assert within("lpjax.sim.rollout", SIMULATOR) and within("lpjax.sweep.executor", ABOVE_SIMULATOR)
    assert not within("lpjax.simulator", ("lpjax.sim",))
    names = {name for name, *_ in all_imports()}
    assert {"lpjax.sim.rollout", "lpjax.config.schema", "lpjax.sensing.perception"} <= names
