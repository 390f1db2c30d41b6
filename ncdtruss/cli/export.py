"""``ncdtruss export RUN_DIR --state K -o FILE``: one state of a run's time series as a mesh file."""
import argparse

from ..errors import InputError

EPILOG = """\
examples:
  ncdtruss run --write vtu -o output/demo
  ncdtruss export output/demo -o last.msh                     # the last written state, Gmsh 2.2
  ncdtruss export output/demo --state first -o initial.vtu
  ncdtruss export output/demo --state 120 -o s120.xdmf        # + s120.h5 beside it
  ncdtruss export output/demo --state 120 -o s120.msh --format gmsh   # Gmsh 4.1

The format follows FILE's extension: any format meshio writes that holds line cells
(.msh, .vtu, .vtk, .xdmf, ...). Particles are points 0..n-1; a bond across the periodic
seam is drawn as two segments to ghost points, as in the run's series. Every point and
cell field of the series is kept, plus cell data `period`; field data (state, load,
sigma22, L, ...) only in .vtu. The file reads back as a network with
ncdtruss.io.mesh.read_network. The run must have written a series (--write vtu or xdmf).
"""


def add_parser(sub):
    p = sub.add_parser(
        "export", help="write one state of a run's time series as a mesh file (.msh, .vtu, .xdmf, ... via meshio)",
        description="Export one written state of a run (network.pvd, else network.xdmf) as a mesh file in "
                    "any format meshio writes, chosen by the output file's extension.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by `ncdtruss run --write vtu` "
                                                     "(or xdmf)")
    p.add_argument("--state", default="last", metavar="K",
                   help="the written state to export: 'last' (default), 'first', or a state index")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="the mesh file to write; its extension picks the format (e.g. .msh, .vtu, .xdmf)")
    p.add_argument("--format", default=None, metavar="NAME",
                   help="a meshio format name overriding the extension, e.g. gmsh (Gmsh 4.1; .msh is "
                        "written as Gmsh 2.2 by default), gmsh22, vtk42, vtu")
    p.set_defaults(func=main)
    return p


def main(args, petsc_args=()):
    from ..io.mesh import export_state

    if petsc_args:
        raise InputError(f"export takes no PETSc options (got {' '.join(petsc_args)})")
    print(export_state(args.run_dir, args.state, args.output, args.format))
    return 0
