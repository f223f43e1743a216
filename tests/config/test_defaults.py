"""Every default is declared once, in the schema: the composed config holds the schema's declared
default for every key except those a chosen preset (conf/<group>/<option>.yaml) sets, and
conf/config.yaml repeats none of them (it keeps its defaults list and what differs, nothing today)."""

import os

import pytest
import yaml
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

import lpjax.conf
from lpjax.config import schema

CONF = os.path.dirname(os.path.abspath(lpjax.conf.__file__))
MISSING = "???"


def leaves(tree, prefix=""):
    """Dotted key -> value of a nested dict (lists are values)."""
    out = {}
    for name, value in tree.items():
        key = f"{prefix}.{name}" if prefix else str(name)
        if isinstance(value, dict):
            out.update(leaves(value, key))
        else:
            out[key] = value
    return out


def declared_defaults() -> dict:
    """Each key's default as the schema declares it (interpolations as written)."""
    return leaves(OmegaConf.to_container(OmegaConf.structured(schema.ConfigSchema), resolve=False))


def file_values(path: str, package: str) -> dict:
    """The keys a YAML file of conf/ sets, dotted from the root of the config (its ``# @package``)."""
    with open(path) as handle:
        text = handle.read()
    body = yaml.load(text, Loader=yaml.BaseLoader) or {}  # strings only: which keys, not how YAML types them
    body.pop("defaults", None)
    if "# @package _global_" in text:
        package = ""
    return leaves(body, package)


def compose_with_choices(overrides):
    with initialize_config_module("lpjax.conf", version_base=None):
        composed = compose("config", overrides=list(overrides), return_hydra_config=True)
    choices = OmegaConf.to_container(composed.hydra.runtime.choices)
    cfg = OmegaConf.masked_copy(composed, [k for k in composed.keys() if k != "hydra"])
    return leaves(OmegaConf.to_container(cfg, resolve=False)), choices


def repeated_defaults(path: str) -> list:
    """The keys a config.yaml-like file sets to the schema's declared default (as composed: typed)."""
    body = file_values(path, "")
    defaults = declared_defaults()
    with initialize_config_module("lpjax.conf", version_base=None):
        typed = leaves(OmegaConf.to_container(compose("config", overrides=[]), resolve=False))
    return sorted(k for k in body if k in defaults and typed.get(k) == defaults[k])


def test_config_yaml_repeats_no_default():
    """conf/config.yaml's body (besides its defaults list) sets only keys of the schema, to other values."""
    path = os.path.join(CONF, "config.yaml")
    assert not repeated_defaults(path), f"conf/config.yaml repeats the schema's defaults of {repeated_defaults(path)}"
    assert set(file_values(path, "")) <= set(declared_defaults())


def test_a_repeated_default_is_found(tmp_path):
    """The check above can fail: a file that states cbf.delta's and sim.steps' defaults again is caught."""
    path = tmp_path / "config.yaml"
    path.write_text("defaults:\n  - lpjax_schema\ncbf:\n  delta: 0.1   # [m]\nsim:\n  steps: 400\n")
    assert repeated_defaults(str(path)) == ["cbf.delta", "sim.steps"]


@pytest.mark.parametrize("overrides", [(), ("fidelity=reference",), ("controller=orca",), ("scenario=intersection",),
                                       ("sensor=lidar",), ("controller=livepoint_plus", "scenario=circle_swap")],
                         ids=lambda o: " ".join(o) or "default")
def test_composed_defaults_are_the_schemas_unless_a_preset_sets_them(overrides):
    composed, choices = compose_with_choices(overrides)
    defaults = declared_defaults()
    set_by = {}
    for group in schema.GROUPS:
        path = os.path.join(CONF, group, f"{choices[group]}.yaml")
        set_by.update({key: path for key in file_values(path, group)})
    set_by.update({key: "config.yaml" for key in file_values(os.path.join(CONF, "config.yaml"), "")})
    assert set(composed) == set(schema.KEYS)
    for key in schema.KEYS:
        if key in set_by:
            continue
        assert composed[key] == defaults[key], \
            f"{' '.join(overrides)}: {key} composes as {composed[key]!r}, the schema declares {defaults[key]!r}"
    # and the presets' keys are what they set (a preset's value wins over the schema's)
    for key, path in set_by.items():
        assert key in schema.KEYS, f"{path} sets {key}, not a schema key"
        assert composed[key] != MISSING, key
    assert not [k for k in schema.KEYS if composed[k] == MISSING]
