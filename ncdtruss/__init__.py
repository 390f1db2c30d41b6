"""ncdtruss: Non-Continuous Deformation plasticity of disordered bond networks on PETSc.

The pipeline, one module per stage: specimen → bonds → element → dofs/assembly →
solver → attach_detach → run, with config, io and the CLI at the edge.
PETSc is imported lazily (see ``ncdtruss._petsc``) so that command-line options can
reach ``petsc4py.init`` first.
"""
from .bonds import Bonds, initial_bonds, interaction_radius
from .config import Config, load as load_config
from .errors import InputError
from .moduli import normalization
from .records import Result
from .driver import Run, make_specimen
from .execute import run
from .specimen import Specimen, generate, read_positions

__version__ = "0.1.0"

__all__ = ["Bonds", "Config", "InputError", "Result", "Run", "Specimen", "generate", "initial_bonds",
           "interaction_radius", "load_config", "make_specimen", "normalization", "read_positions",
           "run", "check_environment", "init_petsc"]


def init_petsc(argv=None):
    """Initialise PETSc with PETSc options (e.g. ``['-ncd_snes_monitor']``) before a run."""
    from ._petsc import init_petsc as _init

    return _init(argv)


def check_environment():
    """Import PETSc and report what was found (used by ``make setup``)."""
    from ._petsc import get_petsc, has_coo, petsc_version

    get_petsc()
    return {"petsc": petsc_version(), "coo_assembly": has_coo()}
