"""The shared pytrees, the config builders, the schema's rules and the report name no control method:
each asks the controller (``lpjax.controllers.get``) for its data, hooks and flags, so a new method
edits none of them (tests/controllers/test_new_controller.py adds one)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import pathlib
import re
import textwrap

from lpjax import controllers
from lpjax.config import schema
from lpjax.scenarios.scene import Scenario
from lpjax.sim import from_config
from lpjax.sim.types import RunInputs, SimConfig, SimParams
from lpjax.sweep import report

#: The registered methods and the baselines' own names (as tests/test_architecture.py has them for the rollout).
NAMES = frozenset(set(controllers.names()) | {"mpc", "rvo2", "orca", "mpnet", "livepoint", "lol", "single"})


def _word(name: str) -> re.Pattern:
    return re.compile(rf"(?<![a-z0-9]){re.escape(name)}(?![a-z0-9])")


def named_in_text(text: str) -> list[str]:
    """The names that occur anywhere in ``text`` (code, strings, comments; any case) as a word ('_' parts too)."""
    return sorted(n for n in NAMES if _word(n).search(text.lower()))


def named_in_code(source: str) -> list[str]:
    """The names that the code of ``source`` uses: in an identifier (a word of it), as a whole string
    constant, or as ``method=<name>`` / ``controller=<name>`` inside a string; prose in strings and
    comments is free (the report says 'the single nearest point')."""
    found = set()
    for node in ast.walk(ast.parse(textwrap.dedent(source))):
        identifiers = []
        if isinstance(node, ast.Name):
            identifiers = [node.id]
        elif isinstance(node, ast.Attribute):
            identifiers = [node.attr]
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            identifiers = [node.name]
        elif isinstance(node, ast.arg):
            identifiers = [node.arg]
        elif isinstance(node, ast.keyword) and node.arg:
            identifiers = [node.arg]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value.strip().lower()
            found |= {n for n in NAMES if text == n or re.search(rf"(method|controller)={re.escape(n)}(?![a-z0-9])", text)}
        for identifier in identifiers:
            found |= {n for n in NAMES if _word(n).search(identifier.lower())}
    return sorted(found)


def schema_rules_source() -> str:
    """``schema.validate`` and every function of lpjax.config.schema it calls, directly or not."""
    module = {name: value for name, value in vars(schema).items() if inspect.isfunction(value)
              and value.__module__ == schema.__name__}
    seen, todo = set(), ["validate"]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        tree = ast.parse(textwrap.dedent(inspect.getsource(module[name])))
        todo += [n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id in module]
    assert {"validate", "check_rules", "_check_sensor", "_check_family", "_check_node"} <= seen, seen
    return "\n".join(inspect.getsource(module[name]) for name in sorted(seen))


def field_names(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)] if dataclasses.is_dataclass(cls) else list(cls._fields)


def test_the_checkers_find_a_method_named():
    assert named_in_code('if method == "lol":\n    pass') == ["lol"]
    assert named_in_code('CBF = ("livepoint", "single")') == ["livepoint", "single"]
    assert named_in_code("x = scenario.orca_obstacles") == ["orca"]
    assert named_in_code('text = f"a replay needs controller={name}" + "with controller.method=mpnet"') == ["mpnet"]
    assert named_in_code('"The barrier follows only the single nearest point"') == []
    assert named_in_text('raise ConfigError("only livepoint has a liveness step")') == ["livepoint"]
    assert named_in_text("# the MPC's discs") == ["mpc"]


def test_the_shared_pytrees_have_no_field_named_for_a_method():
    for cls in (Scenario, SimConfig, SimParams, RunInputs):
        fields = field_names(cls)
        assert "method" in fields or "method_config" in fields or "method_params" in fields, (cls, fields)
        found = sorted({n for field in fields for n in NAMES if _word(n).search(field)})
        assert not found, (cls.__name__, found)


def test_the_schema_rules_name_no_method():
    """validate and the rules it calls: code, messages and comments (their offers of other methods
    are built from the controllers' flags)."""
    found = named_in_text(schema_rules_source())
    assert not found, found


def test_the_report_and_the_config_builders_name_no_method_in_their_code():
    for module in (report, from_config):
        found = named_in_code(pathlib.Path(module.__file__).read_text())
        assert not found, (module.__name__, found)


def test_every_method_declares_what_the_shared_code_asks():
    """Every registered method: hashable static config, its params and scenario data as pytrees (``()``
    for none), a validate hook, flags of the right types."""
    from helpers import compose_config

    for method in controllers.METHODS:
        controller = controllers.get(method)
        cfg = compose_config(f"controller={method}")
        hash(controller.static_config(cfg))
        assert callable(controller.validate) and callable(controller.dynamic_params)
        assert controller.liveness_step in ("none", "optional", "removed")
        for flag in ("reads_barrier_derivatives", "reads_point_cloud", "point_cloud_cbf", "planar_only",
                     "replays_robot", "host_plans"):
            assert isinstance(getattr(controller, flag), bool), (method, flag)
    assert [m for m in controllers.METHODS if controllers.get(m).planar_only] == ["orca", "mpc_cbf", "mpnet"]
    assert [m for m in controllers.METHODS if controllers.get(m).host_plans] == ["mpnet"]
    assert [m for m in controllers.METHODS if controllers.get(m).static_config(compose_config(f"controller={m}"))
            != ()] == ["orca", "mpc_cbf"]
