"""Crash-safe, resumable results: per-chunk Parquet files with hashes, under a config fingerprint.

Layout of an output directory::

    manifest.json             fingerprint of the resolved sweep, the grid, the chunk plan
    chunks/<name>.parquet     the per-run rows of one chunk (``g<group>-<first run>``)
    chunks/<name>.json        written after its Parquet file: sha256 of its bytes, rows, fingerprint
    runs.parquet, summary.csv, config.yaml, meta.json   the final tables (from the chunks)

Every file is written to a temporary name in the same directory and renamed into place, so a
file under its final name is complete. A chunk counts as finished only when its ``.json`` exists,
names this fingerprint, and the Parquet file's sha256 and row count match; anything else (no
record, a truncated or corrupted file, a file of another configuration) is recomputed and never
read as data. Rerunning the same command in the same directory resumes; a different
configuration in a directory that already has a manifest is refused. One process at a time per
directory (an exclusive ``flock`` on ``.lock``). Tables are Parquet/JSON/CSV: nothing is pickled.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import tempfile
from typing import Any, Callable

import pandas as pd

from lpjax.config.schema import ConfigError

FORMAT = 1
MANIFEST = "manifest.json"
CHUNK_DIR = "chunks"

#: Keys that do not change any run's result, left out of the fingerprint.
NOT_FINGERPRINTED = ("mc.devices", "mc.compile_cache", "record", "plots")


_UMASK = os.umask(0)
os.umask(_UMASK)


class StoreError(ConfigError):
    """The output directory cannot be used for this sweep (one line for the user; a ConfigError, so
    every entry point that reports bad input reports it the same way)."""


def atomic_write(path: str, write: Callable[[str], Any]) -> None:
    """Write via ``write(temporary_path)`` then rename into place (never a half-written file)."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.basename(path))
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_json(path: str, data: Any) -> None:
    def write(tmp):
        with open(tmp, "w") as handle:
            json.dump(data, handle, indent=1, sort_keys=True, default=str)

    atomic_write(path, write)


def file_sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _drop(config: dict, dotted: str) -> None:
    node = config
    *parents, leaf = dotted.split(".")
    for name in parents:
        node = node.get(name, {})
    node.pop(leaf, None)


def code_hash() -> str:
    """sha256 over the lpjax package's Python sources: results of other code are not mixed in."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # lpjax/, all its subpackages
    digest = hashlib.sha256()
    sources = sorted(os.path.relpath(os.path.join(folder, name), package)
                     for folder, _, names in os.walk(package) for name in names if name.endswith(".py"))
    for name in sources:
        digest.update(name.replace(os.sep, "/").encode())
        with open(os.path.join(package, name), "rb") as handle:
            digest.update(handle.read())
    return digest.hexdigest()


def fingerprints(points: list[dict], grid_keys: list[str]) -> dict:
    """``run``: what decides this directory's results (resolved configs of every grid point, the
    grid, the code); ``sweep``: the same without ``mc.shard`` (equal for all shards of a sweep)."""
    import copy

    cleaned = []
    for point in points:
        config = copy.deepcopy(point["config"])
        for dotted in NOT_FINGERPRINTED:
            _drop(config, dotted)
        cleaned.append({"values": point["values"], "config": config})
    code = code_hash()
    import jax
    import jaxlib

    # what else decides the bits: JAX's version and its default precision (read without starting a backend)
    numerics = {"jax": jax.__version__, "jaxlib": jaxlib.__version__, "x64": bool(jax.config.jax_enable_x64)}

    def digest(items):
        text = json.dumps({"format": FORMAT, "grid_keys": grid_keys, "points": items, "code": code,
                           "numerics": numerics}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    without_shard = copy.deepcopy(cleaned)
    for item in without_shard:
        _drop(item["config"], "mc.shard")
    return {"run": digest(cleaned), "sweep": digest(without_shard), "code": code, "numerics": numerics}


def _flatten(tree, prefix=""):
    if isinstance(tree, dict):
        out = {}
        for name, value in tree.items():
            out.update(_flatten(value, f"{prefix}.{name}" if prefix else name))
        return out
    return {prefix: tree}


def describe_difference(old: dict, new: dict) -> str:
    """A short text naming what differs between two manifests' sweeps."""
    if len(old.get("points", [])) != len(new["points"]):
        return f"{len(old.get('points', []))} grid points there, {len(new['points'])} here"
    for before, after in zip(old["points"], new["points"]):
        a, b = _flatten(before["config"]), _flatten(after["config"])
        changed = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        if changed:
            shown = ", ".join(f"{k}: {a.get(k)!r} there, {b.get(k)!r} here" for k in changed[:3])
            return shown + (f" and {len(changed) - 3} more" if len(changed) > 3 else "")
        if before["values"] != after["values"]:
            return f"grid {before['values']} there, {after['values']} here"
    if old.get("grid_keys") != new["grid_keys"]:
        return f"swept keys {old.get('grid_keys')} there, {new['grid_keys']} here"
    if old.get("fingerprint", {}).get("code") != new["fingerprint"]["code"]:
        return "written by different lpjax code"
    if old.get("fingerprint", {}).get("numerics") != new["fingerprint"]["numerics"]:
        return f"JAX numerics {old.get('fingerprint', {}).get('numerics')} there, {new['fingerprint']['numerics']} here"
    return "a different fingerprint"


class ChunkStore:
    """The chunk files of one output directory (see the module docstring)."""

    def __init__(self, directory: str, manifest: dict):
        self.directory = directory
        self.manifest = manifest
        self.fingerprint = manifest["fingerprint"]["run"]
        self.chunk_dir = os.path.join(directory, CHUNK_DIR)
        self._lock = None

    def open(self) -> None:
        """Refuse a directory of another sweep, take the lock, write the manifest (first use)."""
        path = os.path.join(self.directory, MANIFEST)
        old = None
        if os.path.exists(path):
            try:
                with open(path) as handle:
                    old = json.load(handle)
            except (OSError, ValueError):
                old = None  # an unreadable manifest cannot vouch for anything: start again
        if old is not None and old.get("fingerprint", {}).get("run") != self.fingerprint:
            raise StoreError(f"hydra.run.dir={self.directory}: holds results of another sweep "
                             f"({describe_difference(old, self.manifest)}); use another directory or remove it")
        os.makedirs(self.chunk_dir, exist_ok=True)
        self._lock = open(os.path.join(self.directory, ".lock"), "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise StoreError(f"hydra.run.dir={self.directory}: in use by another running sweep") from None
        for name in os.listdir(self.chunk_dir):  # temporaries of a killed process
            if name.startswith(".tmp-"):
                os.remove(os.path.join(self.chunk_dir, name))
        if old is None:
            write_json(path, self.manifest)

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _paths(self, name: str) -> tuple[str, str]:
        return os.path.join(self.chunk_dir, f"{name}.parquet"), os.path.join(self.chunk_dir, f"{name}.json")

    def load(self, name: str, rows: int) -> pd.DataFrame | None:
        """The finished chunk ``name`` of ``rows`` rows, or None when it must be (re)computed."""
        data_path, record_path = self._paths(name)
        try:
            with open(record_path) as handle:
                record = json.load(handle)
        except (OSError, ValueError):
            return None
        if (record.get("fingerprint") != self.fingerprint or record.get("rows") != rows
                or not os.path.exists(data_path) or file_sha256(data_path) != record.get("sha256")):
            return None
        frame = pd.read_parquet(data_path)
        return frame if len(frame) == rows else None

    def save(self, name: str, frame: pd.DataFrame) -> pd.DataFrame:
        """Write one chunk (data, then its record) and return it as read back from disk."""
        data_path, record_path = self._paths(name)
        if os.path.exists(record_path):
            os.remove(record_path)  # a stale record must never vouch for the new file
        atomic_write(data_path, lambda p: frame.to_parquet(p, index=False))
        write_json(record_path, {"fingerprint": self.fingerprint, "rows": len(frame), "sha256": file_sha256(data_path)})
        return pd.read_parquet(data_path)


class MemoryStore:
    """The store of a sweep that writes nothing (the Python API, :mod:`lpjax.api`): no chunk is
    finished beforehand, and a saved chunk is returned as Parquet reads it back (from memory), so
    its rows have the columns and dtypes of the runs.parquet the command line writes."""

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def load(self, name: str, rows: int) -> None:
        return None

    def save(self, name: str, frame: pd.DataFrame) -> pd.DataFrame:
        import io

        buffer = io.BytesIO()
        frame.to_parquet(buffer, index=False)
        buffer.seek(0)
        return pd.read_parquet(buffer)
