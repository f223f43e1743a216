"""From command-line overrides to validated configs: Hydra's override grammar, lpjax's own sweep
expansion (comma lists, ``range()``, ``choice()``: a Cartesian grid of :class:`GridPoint`) and the
composition of each point against :mod:`lpjax.config.schema`. Nothing here starts JAX, so the runtime can
compose a config before it sets up devices and the compile cache.
"""

from __future__ import annotations

import dataclasses
import itertools

from lpjax.config.derived import DERIVED_KEYS
from lpjax.config.schema import ConfigError, GROUPS, check_delete, check_override, error_text, validate


@dataclasses.dataclass
class GridPoint:
    overrides: list[str]  # full override list for compose
    values: dict[str, str]  # swept key -> value as written
    #: derived key (lpjax.config.derived.DERIVED_KEYS) -> whether it followed its default here (left unset);
    #: filled by compose_points
    derived: dict[str, bool] = dataclasses.field(default_factory=dict)


def derived_here(cfg) -> dict[str, bool]:
    """Derived key -> whether ``cfg`` (composed, not yet resolved) leaves it to its default interpolation."""
    from omegaconf import OmegaConf

    out = {}
    for key in DERIVED_KEYS:
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(cfg, parent)
        out[key] = node is not None and leaf in node and OmegaConf.is_interpolation(node, leaf)
    return out


def override_key(override: str) -> str:
    """The key (or group) an override sets: the text before its first ``=``, without ``+``/``~``."""
    return override.split("=", 1)[0].lstrip("+~")


def expand_overrides(overrides: list[str]) -> tuple[list[str], list[GridPoint]]:
    """Split Hydra overrides into the fixed ones and the grid of swept values (Cartesian product)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from hydra.errors import OverrideParseException

    parser = OverridesParser.create()
    parsed = []
    for line in overrides:
        try:
            parsed.extend(parser.parse_overrides([line]))
        except OverrideParseException as error:
            raise ConfigError(f"{line}: not valid override syntax ({str(error).strip().splitlines()[0]})") from None
    fixed, swept = [], []
    for override in parsed:
        if override.is_sweep_override():
            values = list(override.sweep_string_iterator())
            swept.append((override.get_key_element(), override.key_or_group, values))
        else:
            fixed.append(override.input_line)
    points = []
    for combination in itertools.product(*[values for _, _, values in swept]) if swept else [()]:
        point_overrides = [f"{element}={value}" for (element, _, _), value in zip(swept, combination)]
        values = {key: value for (_, key, _), value in zip(swept, combination)}
        points.append(GridPoint(fixed + point_overrides, values))
    return fixed, points


def check_overrides(points: list[GridPoint], group_options: dict[str, list[str]]) -> None:
    """Check every override of every grid point against the schema (types, ranges, unknown keys)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    seen = set()
    for point in points:
        for override in parser.parse_overrides(point.overrides):
            if override.input_line in seen:
                continue
            seen.add(override.input_line)
            key = override.key_or_group
            if override.is_delete():
                check_delete(key)
            elif not override.package:  # (group@package=option is Hydra's to check)
                check_override(key, [override.value()], group_options)


def compose_points(points: list[GridPoint], resolve: bool = True):
    """Compose and validate every grid point's config before anything compiles (no JAX backend).

    Returns [(cfg, hydra_cfg)], ``cfg`` with its interpolations resolved unless ``resolve`` is
    false (``--cfg`` shows them as written); raises :class:`~lpjax.config.schema.ConfigError` with one line.
    """
    from contextlib import nullcontext

    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    configs = []
    # inside a Hydra app (``-m`` jobs) the config search path is already set up
    context = nullcontext() if GlobalHydra.instance().is_initialized() else initialize_config_module(
        "lpjax.conf", version_base=None)
    with context:
        loader = GlobalHydra.instance().config_loader()
        check_overrides(points, {group: loader.get_group_options(group) for group in GROUPS})
        for point in points:
            try:
                composed = compose("config", overrides=point.overrides, return_hydra_config=True)
                hydra_cfg = composed.hydra
                cfg = OmegaConf.masked_copy(composed, [k for k in composed.keys() if k != "hydra"])
                point.derived = derived_here(cfg)
                if resolve:
                    OmegaConf.resolve(cfg)
            except (HydraException, OmegaConfBaseException) as error:
                raise ConfigError(error_text(error)) from None
            validate(cfg)
            configs.append((cfg, hydra_cfg))
    return configs
