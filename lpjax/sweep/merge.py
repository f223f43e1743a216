"""``python -m lpjax.merge SHARD_DIR... --out DIR`` -- combine the shards of one sweep.

Each shard directory is the output of one ``mc.shard=i/n`` job of the same sweep (same
resolved configuration but for ``mc.shard``, same lpjax code). The merge checks that every
shard is finished (its ``complete.json`` names its fingerprint and the sha256 of its
``runs.parquet``), that the shards belong to one sweep and that each of ``0/n ... n-1/n``
appears exactly once; it then writes ``runs.parquet`` (rows in the unsharded order: grid
points in group order, runs ascending), ``summary.csv`` and ``config.yaml`` as an unsharded
run of the same sweep would, and ``merge.json`` naming its sources. Any problem: one line on
stderr, exit code 2, nothing written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import pandas as pd

from lpjax.config.schema import parse_shard
from lpjax.sweep.executor import failure_lines, format_summary
from lpjax.sweep.results import summarize
from lpjax.sweep.store import MANIFEST, atomic_write, file_sha256, write_json


class MergeError(ValueError):
    """Shards that cannot be merged (one line for the user)."""


def _read_json(path: str) -> dict:
    try:
        with open(path) as handle:
            return json.load(handle)
    except (OSError, ValueError) as error:
        raise MergeError(f"{path}: not readable ({error.__class__.__name__}); is the shard finished?") from None


def read_shard(directory: str) -> tuple[dict, pd.DataFrame]:
    """A finished shard's manifest and runs, after checking its completion record and hash."""

    manifest = _read_json(os.path.join(directory, MANIFEST))
    complete = _read_json(os.path.join(directory, "complete.json"))
    if complete.get("fingerprint", {}).get("run") != manifest["fingerprint"]["run"]:
        raise MergeError(f"{directory}: its complete.json is of another sweep than its manifest; rerun the shard")
    runs_path = os.path.join(directory, "runs.parquet")
    if not os.path.exists(runs_path) or file_sha256(runs_path) != complete["outputs"].get("runs.parquet"):
        raise MergeError(f"{runs_path}: missing or changed since the shard finished; rerun the shard")
    return manifest, pd.read_parquet(runs_path)


def merge(directories: list[str], out: str) -> dict:
    """Merge shard directories into ``out``; returns the merged runs and summary."""
    from omegaconf import OmegaConf

    if not directories:
        raise MergeError("no shard directories given")
    shards = [read_shard(d) for d in directories]
    first = shards[0][0]
    for directory, (manifest, _) in zip(directories, shards):
        if manifest["fingerprint"]["sweep"] != first["fingerprint"]["sweep"]:
            raise MergeError(f"{directory}: is a shard of another sweep than {directories[0]} "
                             "(configuration or lpjax code differ)")
    positions = [parse_shard(manifest["shard"]) for manifest, _ in shards]
    counts = {n for _, n in positions}
    if len(counts) != 1:
        raise MergeError(f"mc.shard: the shards split the sweep differently ({sorted(counts)} parts)")
    (n,) = counts
    found = sorted(i for i, _ in positions)
    if found != list(range(n)):
        missing = sorted(set(range(n)) - set(found))
        twice = sorted({i for i in found if found.count(i) > 1})
        raise MergeError(f"mc.shard: need each of 0/{n}..{n - 1}/{n} once; "
                         f"missing {[f'{i}/{n}' for i in missing]}, repeated {[f'{i}/{n}' for i in twice]}")
    runs = pd.concat([frame for _, frame in shards], ignore_index=True)
    rank = {point: r for r, point in enumerate(first["point_order"])}
    order = np.lexsort((runs["run"].to_numpy(), runs["point"].map(rank).to_numpy()))
    runs = runs.iloc[order].reset_index(drop=True)
    summary = summarize(runs, first["grid_keys"], first["num_robots"], first["paper_labels"])
    resolved = OmegaConf.load(os.path.join(directories[0], "config.yaml"))  # key order as written
    for point in resolved.points:
        point.config.mc.shard = None
    os.makedirs(out, exist_ok=True)
    atomic_write(os.path.join(out, "runs.parquet"), lambda p: runs.to_parquet(p, index=False))
    atomic_write(os.path.join(out, "summary.csv"), lambda p: summary.to_csv(p, index=False))
    atomic_write(os.path.join(out, "config.yaml"),
                 lambda p: OmegaConf.save(resolved, p))
    write_json(os.path.join(out, "merge.json"), {"sources": [os.path.abspath(d) for d in directories],
                                                  "shards": [m["shard"] for m, _ in shards],
                                                  "fingerprint": first["fingerprint"]["sweep"],
                                                  "total_runs": int(len(runs))})
    return {"runs": runs, "summary": summary, "output_dir": out}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lpjax.merge", description=__doc__.split("\n\n")[0])
    parser.add_argument("shards", nargs="+", help="output directories of the shard jobs")
    parser.add_argument("--out", required=True, help="directory for the merged runs.parquet / summary.csv")
    args = parser.parse_args(argv)
    try:
        result = merge(args.shards, args.out)
    except MergeError as error:
        print(f"lpjax.merge: error: {error}", file=sys.stderr)
        return 2

    print(format_summary(result["summary"]))
    print(f"\n{len(result['runs'])} runs from {len(args.shards)} shard(s); results in {args.out}")
    for line in failure_lines(result["summary"]):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
