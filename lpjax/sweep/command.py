"""``python -m lpjax.sweep [overrides...]`` -- the Monte-Carlo sweep entry point.

Sweep overrides (``key=a,b,c``, ``range(...)``, ``choice(...)``; several swept keys form a
Cartesian grid) are expanded by lpjax itself with Hydra's own override grammar, so no ``-m`` is
needed. Grid points that differ only in dynamic keys (``lpjax.sim.from_config.DYNAMIC_KEYS``) share one
compiled, vmapped program; each combination of static values (scenario, controller, fidelity,
steps, ...) is a group compiled once. ``-m``/``--multirun`` keeps its Hydra meaning: one job per
value through any Hydra launcher, each job a batch of its own.

Every override is checked against the schema (``lpjax.config.schema``: types, ranges, choices, unknown
keys), each element of a sweep list on its own, then every grid point's composed config, before
anything compiles: a bad value is one line on stderr and exit code 2, with nothing written.

Hydra's flags (``--help``, ``--cfg job|hydra|all``, ``--info``, ``--shell-completion``) are
:mod:`lpjax.config.cli`'s; what is printed after a run (per grid point how its runs ended and why, compile
and run times, the files written) is :mod:`lpjax.sweep.report`'s.

Outputs, in Hydra's run directory (``hydra.run.dir=...``): ``runs.parquet`` (one row per run),
``summary.csv`` (one row per grid point), ``config.yaml`` (the resolved config of each grid
point), ``meta.json`` (lpjax version and commit, Python and JAX versions, command, seed, device,
compile and run times, chunks computed/reused) and, with
``record=[...]``, the recorded trajectories (``trajectories.npz``) and a top-down plot
(``trajectories.png``). Results are written per chunk as they finish (``chunks/``, see
``lpjax.sweep.store``): rerunning the same command in the same directory resumes after a crash or a kill.
``mc.shard=i/n`` runs the runs with index % n == i of every grid point; ``python -m lpjax.merge``
combines the shards.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException

from lpjax.config import cli
from lpjax.config.compose import GridPoint, compose_points, expand_overrides
from lpjax.config.schema import ConfigError
from lpjax.sweep.store import StoreError


def _multirun(argv: list[str]) -> None:
    """``-m``: Hydra's own multirun; each job runs its (single) grid point as one batch.

    Every job's config is validated here first, so a bad value stops the command before Hydra
    creates a sweep directory or a launcher starts a job. Nothing here starts JAX's backend:
    launchers must start fresh processes (joblib's loky backend, Slurm jobs), never fork one
    that runs JAX.
    """
    # the sweep's work (JAX) only once a job runs: --help, --cfg and validation stay JAX-free
    from lpjax.sweep.executor import execute, report

    _, jobs = expand_overrides([a for a in argv if a not in ("-m", "--multirun")])
    compose_points(jobs)

    @hydra.main(config_path="pkg://lpjax.conf", config_name="config", version_base=None)
    def job(cfg) -> None:
        task = list(HydraConfig.get().overrides.task)
        result = execute([GridPoint(task, {})], output_dir=HydraConfig.get().runtime.output_dir, quiet=True)
        print(report(result))

    sys.argv = [sys.argv[0]] + argv
    job()


def _error_line(error: Exception) -> str | None:
    """The one-line message of a user error (config, store, Hydra grammar), else None."""
    if isinstance(error, (ConfigError, StoreError)):
        return str(error)
    if isinstance(error, HydraException):
        return str(error).strip().splitlines()[0]
    return None


def run_command(prog: str, doc: str, argv: list[str] | None, body, own_help: bool = False) -> int:
    """The frame of lpjax's commands: ``-h``/``--help`` prints ``doc`` (unless ``own_help``: the body
    answers it); ``body(argv)`` runs and its int is the exit code; a user error (config, store,
    Hydra grammar) is one line on stderr, exit 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not own_help and any(a in ("-h", "--help") for a in argv):
        print(doc)
        return 0
    try:
        return body(argv)
    except Exception as error:
        line = _error_line(error)
        if line is None:
            raise
        print(f"{prog}: error: {line}", file=sys.stderr)
        return 2


def _sweep(argv: list[str]) -> int:
    args = cli.parse(argv)
    if args.help:
        print(cli.help_text(__doc__))
        return 0
    if args.hydra_help:
        print(cli.hydra_help())
        return 0
    if args.version:
        print(cli.version_text())
        return 0
    if args.shell_completion:
        return cli.shell_completion(args.overrides)
    if args.cfg is not None or args.info is not None:
        _, points = expand_overrides(args.overrides)
        if args.cfg is not None:
            print(cli.show_cfg(points, args.cfg, resolve=args.resolve, package=args.package))
            return 0
        return cli.show_info(points, args.info)
    if args.multirun:
        _multirun(["-m", *args.overrides])
        return 0
    from lpjax.sweep.executor import execute, report  # JAX: only when the sweep runs (see _multirun)

    _, points = expand_overrides(args.overrides)
    print(report(execute(points)))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command("lpjax.sweep", __doc__, argv, _sweep, own_help=True)


if __name__ == "__main__":
    sys.exit(main())
