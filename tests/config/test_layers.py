"""The config layer imports no JAX: the key declarations, the composition and the command line's
flags (lpjax.config) load without it, and ``python -m lpjax.sweep --help`` prints every key without
starting it. Each check runs in a fresh interpreter (this test process has JAX loaded already)."""

import dataclasses
import os
import subprocess
import sys

from lpjax.config import choices, schema

#: The config layer's modules (lpjax/config/).
CONFIG_MODULES = ("lpjax.config", "lpjax.config.choices", "lpjax.config.schema", "lpjax.config.compose",
                  "lpjax.config.cli")


def _fresh_python(*args: str) -> subprocess.CompletedProcess:
    # the repository root first on the path, as pytest's run has it (the worktree's code, not an install's)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env = {**os.environ, "PYTHONPATH": path, "JAX_PLATFORMS": "cpu"}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300, env=env)


def test_config_modules_import_without_jax():
    code = ("import sys\n" + "".join(f"import {m}\n" for m in CONFIG_MODULES)
            + "print(sorted(m for m in sys.modules if m == 'jax' or m.startswith(('jax.', 'jaxlib'))))")
    result = _fresh_python("-c", code)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]", f"the config layer imported {result.stdout.strip()}"


def test_the_check_can_fail():
    """The same probe reports JAX where a module does import it (so the test above can fail)."""
    result = _fresh_python("-c", "import sys, lpjax.sim.types; print('jax' in sys.modules)")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "True"


def _imported(importtime_stderr: str) -> set:
    """The modules ``python -X importtime`` reports as imported (the last column of each line)."""
    return {line.rpartition("|")[2].strip() for line in importtime_stderr.splitlines()
            if line.startswith("import time:") and "|" in line}


def test_sweep_help_does_not_import_jax():
    """The command itself, as a user runs it: ``-X importtime`` lists every module the process
    imported; no ``jax`` among them. (Validating a config does import it: the rules ask the
    controller, lpjax.config.schema.check_rules.)"""
    result = _fresh_python("-X", "importtime", "-m", "lpjax.sweep", "--help")
    assert result.returncode == 0, result.stderr[-2000:]
    modules = _imported(result.stderr)
    assert "lpjax.config.schema" in modules and "omegaconf" in modules  # the probe sees the imports
    jax_modules = sorted(m for m in modules if m == "jax" or m.startswith(("jax.", "jaxlib")))
    assert not jax_modules, jax_modules[:10]
    assert "liveness.zeta = 2.0" in result.stdout and "controller.method = livepoint" in result.stdout


def test_choices_are_declared_once():
    """The code modules' choice tuples are the config layer's objects (imported, not copied), and
    the schema's keys name them."""
    from lpjax import controllers
    from lpjax.barriers import point_cloud
    from lpjax.liveness import hold, robot_set
    from lpjax.sensing import nearest, sensors
    from lpjax.sim import types

    assert point_cloud.BARRIERS is choices.BARRIERS and point_cloud.HESSIANS is choices.HESSIANS
    assert point_cloud.MULTI_COUNTS is choices.MULTI_COUNTS
    assert hold.HOLDS is choices.HOLDS and robot_set.RULES is choices.RULES
    assert sensors.SENSORS is choices.SENSORS and nearest.SEARCHES is choices.SEARCHES
    assert types.ORDERS is choices.ORDERS and types.DERIVATIVES is choices.DERIVATIVES
    assert controllers.METHODS is choices.METHODS and set(controllers.MODULES) == set(choices.METHODS)
    for key, declared in (("cbf.barrier", choices.BARRIERS), ("liveness.hold", choices.HOLDS),
                          ("sensor.model", choices.SENSORS), ("sim.order", choices.ORDERS),
                          ("sim.nearest", choices.NEAREST_SEARCHES), ("sim.dtype", choices.DTYPES),
                          ("controller.method", choices.METHODS)):
        assert schema.KEYS[key].meta["choices"] is declared, key
    # SimConfig's own check of a directly built config reads the same declarations: each section field
    # is a schema key, and a value beyond the schema's choices only where the code adds one (indexed)
    for section, cls in types.CONFIG_SECTIONS.items():
        for field in dataclasses.fields(cls):
            assert f"{section}.{field.name}" in schema.KEYS, f"{section}.{field.name}"
    for key, allowed in types.EXTRA_CHOICES.items():
        assert set(schema.KEYS[key].meta["choices"]) <= set(allowed), key
