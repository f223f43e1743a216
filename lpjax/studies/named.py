"""Named studies (``sweeps/*.args``) as override lists, for notebooks and scripts.

A study file holds one override per line (``#`` starts a comment line), the command line's grammar
(``key=a,b`` sweeps). :func:`read` returns its overrides in order; :func:`overrides` applies changes
by key (replace a line's value, or add one), so a notebook can run the study as committed or at a
small size: ``lpjax.run(studies.overrides("liveness_phase", {"liveness.zeta": "1.5,3"}))``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping

from lpjax.config.compose import override_key


def sweeps_dir(start: str | os.PathLike | None = None) -> Path:
    """The repository's ``sweeps/`` folder: ``$LPJAX_SWEEPS`` if set, else the first ``sweeps/``
    holding a README.md in ``start`` (default: the working directory) or a folder above it, else the
    one beside the package (a checkout). FileNotFoundError if none."""
    if os.environ.get("LPJAX_SWEEPS"):
        return Path(os.environ["LPJAX_SWEEPS"])
    here = Path(start or os.getcwd()).resolve()
    for folder in (here, *here.parents, Path(__file__).resolve().parents[2]):
        candidate = folder / "sweeps"
        if (candidate / "README.md").is_file():
            return candidate
    raise FileNotFoundError(f"no sweeps/ folder in {here} or above it (set LPJAX_SWEEPS)")


def read(name: str, folder: str | os.PathLike | None = None) -> list[str]:
    """The overrides of study ``name`` (``sweeps/<name>.args``), comments and blank lines dropped."""
    path = Path(folder) if folder is not None else sweeps_dir()
    path = path / f"{name}.args"
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.args"))
        raise FileNotFoundError(f"study {name!r}: no {path}; studies: {', '.join(known)}")
    lines = [line.strip() for line in path.read_text().splitlines()]
    return [line for line in lines if line and not line.startswith("#")]


#: The key (or group) an override sets (the override grammar's, :func:`lpjax.config.compose.override_key`).
key_of = override_key


def overrides(name: str, changes: Mapping[str, str] | None = None, folder: str | os.PathLike | None = None, *,
              runs: int | None = None, steps: int | None = None) -> list[str]:
    """Study ``name``'s overrides with ``changes`` applied: key -> value text (the override grammar:
    ``"0.1,0.4"``, ``"intersection"``) replaces the line of that key, or is appended when no line
    sets it; a value of None drops the key's line. ``runs`` and ``steps`` (None: the study's) are
    the changes ``mc.runs`` and ``sim.steps``."""
    lines = read(name, folder)
    changes = dict(changes or {})
    for key, value in (("sim.steps", steps), ("mc.runs", runs)):
        if value is not None:
            changes[key] = str(value)
    out = []
    for line in lines:
        key = key_of(line)
        if key in changes:
            value = changes.pop(key)
            if value is not None:
                out.append(f"{key}={value}")
        else:
            out.append(line)
    out += [f"{key}={value}" for key, value in changes.items() if value is not None]
    return out
