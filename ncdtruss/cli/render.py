"""``ncdtruss render RUN_DIR``: pictures of the bond network from a run's time series."""
import argparse

from ..errors import InputError

EPILOG = """\
examples:
  ncdtruss run --write vtu -o output/demo_series
  ncdtruss render output/demo_series                      # the last state, coloured by force
  ncdtruss render output/demo_series --states 0,120,last --color strain
  ncdtruss render output/demo_series --states all:4 --gif --size 800x600
  ncdtruss render output/demo_series --magnify 20        # displacements drawn 20 times larger

Each frame highlights the bonds attached (green halo) and detached (dashed magenta)
since the previous rendered frame (the first frame: since the written state before it).
Arrows mark the loaded top row, hatching the bottom row (u_y = 0); the bar under the
specimen is a length scale in ax.

Files: OUTDIR/state_SSSSSS_COLOR.png per state, OUTDIR/network_COLOR.gif with --gif.
The series is written by `ncdtruss run --write vtu` (or xdmf); see docs/visualization.md.
"""
from ..io.render import COLORS


def add_parser(sub):
    p = sub.add_parser(
        "render", help="render PNGs (and a GIF) of the bond network from a run's time series",
        description="Render the bond network of a run off-screen from the time series the run wrote "
                    "(network.pvd, else network.xdmf): bonds coloured by a field, newly attached bonds "
                    "highlighted and bonds detached since the previous rendered frame dashed, the "
                    "periodic seam, the loaded top row and the supported bottom row drawn, with a length "
                    "scale. Works on finished and interrupted runs.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by `ncdtruss run --write ...`")
    p.add_argument("--states", default="last", metavar="LIST",
                   help="written states to render: 'last' (default), 'first', 'all', or a comma list of "
                        "state indices and inclusive ranges, e.g. '0,50-80,last'; append ':K' to an "
                        "'all' or a range to take every K-th written state, e.g. 'all:5'")
    p.add_argument("--color", choices=tuple(COLORS), default="force",
                   help="colour the bonds by axial force [c0] (default), strain, or age (states since "
                        "the bond was born)")
    p.add_argument("--gif", action="store_true",
                   help="also write an animated GIF of the rendered states (OUTDIR/network_COLOR.gif)")
    p.add_argument("--fps", type=float, default=8.0, help="GIF frames per second (default 8)")
    p.add_argument("--size", default="1200x900", metavar="WxH",
                   help="image size in pixels (default 1200x900)")
    p.add_argument("--magnify", type=float, default=1.0, metavar="K",
                   help="draw the displacements K times larger, each point at x0 + K (x - x0), with the "
                        "periodic images and the seam following (default 1: true scale; a 1%% strain is "
                        "invisible at K = 1, try K = 10 to 50); K must be > 0; the title says K when it is "
                        "not 1. Needs the point field 'displacement' in the series")
    p.add_argument("-o", "--output", metavar="OUTDIR", help="where to write the pictures (default RUN_DIR/render)")
    p.set_defaults(func=main)
    return p


def main(args, petsc_args=()):
    from ..io.render import parse_size, render

    if petsc_args:
        raise InputError(f"render takes no PETSc options (got {' '.join(petsc_args)})")
    paths = render(args.run_dir, states=args.states, color=args.color, size=parse_size(args.size),
                   outdir=args.output, gif=args.gif, fps=args.fps, magnify=args.magnify)
    for p in paths:
        print(p)
    return 0
