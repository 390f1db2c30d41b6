"""ncdtruss: Non-Continuous Deformation plasticity of disordered bond networks on PETSc.

The pipeline, one module per stage: specimen → bonds → element → dofs/assembly →
solver → attach_detach → run, with config, io and the CLI at the edge.
PETSc is imported lazily (see ``ncdtruss._petsc``) so that command-line options can
reach ``petsc4py.init`` first.
"""
# the public names, imported on first use (``import ncdtruss.cli`` stays light: the
# command line imports only what the command needs)
_EXPORTS = {
    "Bonds": "bonds", "initial_bonds": "bonds", "interaction_radius": "bonds",
    "Config": "config", "load_config": ("config", "load"), "InputError": "errors",
    "normalization": "moduli", "Result": "records", "Run": "driver", "make_specimen": "driver",
    "run": "execute", "Specimen": "specimen", "generate": "specimen", "read_positions": "specimen",
}


def __getattr__(name):
    where = _EXPORTS.get(name)
    if where is None:
        raise AttributeError(f"module 'ncdtruss' has no attribute {name!r}")
    module, attr = (where, name) if isinstance(where, str) else where
    import importlib

    value = getattr(importlib.import_module(f".{module}", __name__), attr)
    globals()[name] = value
    return value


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
