"""``python -m lpjax.plot RUN_DIR [--out DIR]`` -- every figure a run directory's files support.

RUN_DIR is a sweep's output directory (``hydra.run.dir``). With trajectories.npz (``record=[...]``):
trajectories.png and, per recorded group, distances.png, liveness.png, speeds.png and
animation.gif (animation.mp4 too where ffmpeg exists). With runs.parquet: arrival_times.png. With
swept keys: rates_<key>.png for each, heatmap.png over the first two. docs/figures.md says what
each shows. The figures go to RUN_DIR (or ``--out``); the files written are listed, then the
figures that were not (and why).

A directory without results (no runs.parquet or config.yaml) is one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import os
import sys

from lpjax.figures.plots import PlotError, write_figures
from lpjax.sweep.report import file_note, wrap

PROG = "lpjax.plot"


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=f"python -m {PROG}", description="Write every figure a run directory's files "
                                     "support (docs/figures.md) and list them.",
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a sweep's output directory (hydra.run.dir)")
    parser.add_argument("--out", metavar="DIR", default=None, help="write the figures here (default: RUN_DIR)")
    parser.add_argument("--dpi", type=int, default=120, help="resolution of the PNG figures (default: 120)")
    parser.add_argument("--frames", type=int, default=60, help="at most about this many animation frames (default: 60)")
    parser.add_argument("--no-animation", action="store_true", help="skip the animation (the slowest figure)")
    parser.add_argument("--only", nargs="+", metavar="KIND", default=None,
                        help="only these figures: trajectories distances liveness speeds animation arrival_times "
                             "rates heatmap")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")  # the host computations are small; never wait for a device

    try:
        written, skipped = write_figures(args.run_dir, args.out, dpi=args.dpi, max_frames=args.frames,
                                         animate=not args.no_animation, only=args.only)
    except PlotError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    if not written:
        print(f"{PROG}: error: {args.run_dir}: nothing to plot ({'; '.join(skipped) or 'no figure applies'})",
              file=sys.stderr)
        return 2
    out = os.path.abspath(args.out if args.out is not None else args.run_dir)
    print(f"wrote {out}{os.sep}")
    width = max(len(name) for name in written)
    for name in written:
        for line in wrap(file_note(name), f"  {name.ljust(width)}  ", " " * (width + 4)):
            print(line)
    for line in skipped:
        for text in wrap(line, "  not written: ", "    "):
            print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
