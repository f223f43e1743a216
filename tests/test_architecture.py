"""The package's shape: no import cycle among lpjax's modules (imports inside functions count too),
and a rollout that names no control method (each method is a module under lpjax/controllers/)."""

import ast
import pathlib
import re

import lpjax

PACKAGE = pathlib.Path(lpjax.__file__).parent


def module_name(path: pathlib.Path) -> str:
    parts = ("lpjax",) + path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the lpjax modules it imports anywhere in its source (``from a import b`` counts as
    ``a.b`` when ``a.b`` is a module, else ``a``)."""
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                           for alias in node.names]
            else:
                continue
            for target in targets:
                while target and target not in modules:  # a name inside a module: the module
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges.add(target)
        graph[name] = edges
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


def test_rollout_names_no_control_method():
    """The rollout is blind to methods: no registered method name (nor a baseline's) appears in
    lpjax/rollout.py, code, strings or comments."""
    from lpjax.controllers import METHODS

    text = (PACKAGE / "sim" / "rollout.py").read_text().lower()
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
