"""Locating and initialising petsc4py.

Debian's ``python3-petsc4py`` installs the module under
``/usr/lib/petscdir/petsc<ver>/<arch>/lib/python3/dist-packages`` and adds it to
``sys.path`` through a ``.pth`` file that expects ``/usr/lib/petsc`` (made only by
``petsc-dev``) or ``$PETSC_DIR``. Without either, ``import petsc4py`` fails. We look
for that directory ourselves so that ``import ncdtruss`` works without the user
exporting anything. A petsc4py that is importable already (conda, pip, a newer
Debian) is always preferred.

PETSc reads its options database when it is initialised, so the command line
(``-ncd_snes_monitor`` ...) must reach ``petsc4py.init`` before the first
``from petsc4py import PETSc``. The library therefore never imports PETSc at
import time; :func:`get_petsc` does, once.
"""
from __future__ import annotations

import glob
import os
import sys

_PETSC = None


def _debian_candidates():
    pats = [
        "/usr/lib/petscdir/petsc*/*-real/lib/python3/dist-packages",
        "/usr/lib/petscdir/petsc*/*/lib/python3/dist-packages",
    ]
    seen = []
    for pat in pats:
        for d in sorted(glob.glob(pat), reverse=True):
            if d not in seen and os.path.isdir(os.path.join(d, "petsc4py")):
                seen.append(d)
    return seen


# Open MPI's start-up of a process not launched by mpiexec (a singleton) costs ~0.3 s here
# unless it stays isolated and uses shared memory only: set for such processes alone
# (under mpiexec, or when the user chose, nothing is changed)
SINGLETON_MPI = {"OMPI_MCA_ess_singleton_isolated": "1", "OMPI_MCA_btl": "self,vader", "OMPI_MCA_pml": "ob1"}
LAUNCHED_BY_MPIEXEC = ("OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_SIZE", "PMI_RANK", "MPI_LOCALNRANKS")


def _quick_singleton_mpi():
    if not any(k in os.environ for k in LAUNCHED_BY_MPIEXEC):
        for k, v in SINGLETON_MPI.items():
            os.environ.setdefault(k, v)


def import_petsc4py():
    """Import and return the ``petsc4py`` package (not yet initialised)."""
    _quick_singleton_mpi()
    try:
        import petsc4py  # noqa: F401
        return petsc4py
    except ImportError:
        pass
    for d in _debian_candidates():
        if d not in sys.path:
            sys.path.append(d)
        # petsc4py finds its PETSc through PETSC_DIR when it is not configured
        os.environ.setdefault("PETSC_DIR", os.path.dirname(os.path.dirname(os.path.dirname(d))))
        try:
            import petsc4py  # noqa: F401
            return petsc4py
        except ImportError:
            continue
    raise ImportError(
        "ncdtruss needs petsc4py. On Debian/Ubuntu: apt-get install python3-petsc4py "
        "python3-mpi4py (or run `make setup`); elsewhere install petsc4py from conda-forge "
        "or pip and make sure it imports."
    )


def init_petsc(argv=None):
    """Initialise PETSc with ``argv`` (PETSc options) and return the PETSc module.

    Only the first call passes options; later calls return the same module. Options
    given after initialisation can still be inserted with ``PETSc.Options()``.
    """
    global _PETSC
    if _PETSC is not None:
        if argv:
            opts = _PETSC.Options()
            for k, v in parse_petsc_args(argv).items():
                opts[k] = v
        return _PETSC
    petsc4py = import_petsc4py()
    # the program's name first (PETSc skips it); `python -c` has "-c" there, which PETSc
    # would take for an option
    prog = sys.argv[0] if sys.argv and sys.argv[0] and not sys.argv[0].startswith("-") else sys.executable
    args = [prog] + list(argv or [])
    petsc4py.init(args)
    from petsc4py import PETSc

    _PETSC = PETSc
    return PETSc


def get_petsc():
    return init_petsc(None)


def parse_petsc_args(argv):
    """``['-a', '1', '-b']`` -> ``{'a': '1', 'b': ''}`` (option names without dash)."""
    from .config import is_number  # (here: this file also runs alone, see the end)

    out = {}
    i = 0
    argv = list(argv)
    while i < len(argv):
        tok = argv[i]
        if tok.startswith("-") and not is_number(tok):
            name = tok.lstrip("-")
            val = ""
            if i + 1 < len(argv) and (not argv[i + 1].startswith("-") or is_number(argv[i + 1])):
                val = argv[i + 1]
                i += 1
            out[name] = val
        i += 1
    return out


class options_defaults:
    """Context manager: insert PETSc options that are not set yet, remove them on exit.

    ``with options_defaults("ncd_", {"pc_gamg_reuse_interpolation": "true"}): ksp.setFromOptions()``
    gives the object our default while the user's own options (already in the database,
    e.g. from the command line) win, and leaves the database as it was found (DOLFINx's
    way with its solver options): one solver's defaults never leak into another's or into
    a library user's database. Use it only for options PETSc reads in ``setFromOptions``;
    set everything else on the objects themselves.
    """

    def __init__(self, prefix: str, values: dict):
        self.prefix = prefix or ""
        self.values = values
        self.inserted = []

    def __enter__(self):
        opts = get_petsc().Options()
        for name, value in self.values.items():
            key = self.prefix + name
            if not opts.hasName(key):
                opts.setValue(key, value)
                self.inserted.append(key)
        return self

    def __exit__(self, *exc):
        opts = get_petsc().Options()
        for key in self.inserted:
            opts.delValue(key)
        self.inserted = []
        return False


# PETSc log events of ncdtruss's phases (``-log_view`` lists them next to PETSc's own
# SNESSolve, KSPSolve, MatLUFactorNum ...; benchmarks read them with ``getPerfInfo``).
EVENT_NAMES = {
    "kernels": "ncd: kernels",              # element forces and tangents of the bonds
    "assembly": "ncd: assembly",            # element tangents -> CSR values -> the PETSc matrix
    "topology": "ncd: topology",            # DOF map, pattern, PETSc objects of a new bond set
    "rules": "ncd: attach-detach",          # the attach-detach update
    "search": "ncd: neighbour search",      # pairs within R (Verlet list or k-d tree)
    "events": "ncd: event functions",       # the event scheme's event values and root finding
    "descent": "ncd: descent path",         # the energy-descent continuation
    "records": "ncd: records",              # one record per equilibrium state
    "output": "ncd: output",                # observers: series, flushes, checkpoints
    "batch_solve": "ncd: batch LU solves",  # the batch engine's per-lane LU solves (chord or new)
}
_EVENTS = {}


def event(key: str):
    """The PETSc log event of phase ``key`` (one of ``EVENT_NAMES``), a context manager."""
    ev = _EVENTS.get(key)
    if ev is None:
        ev = _EVENTS[key] = get_petsc().Log.Event(EVENT_NAMES[key])
    return ev


def event_times() -> dict:
    """{phase key: (count, seconds)} of ncdtruss's events and PETSc's main ones, since
    logging began (``PETSc.Log.begin()`` or ``-log_view``)."""
    PETSc = get_petsc()
    names = dict(EVENT_NAMES)
    names.update({"snes": "SNESSolve", "ksp": "KSPSolve", "lu_num": "MatLUFactorNum", "lu_sym": "MatLUFactorSym",
                  "pc_setup": "PCSetUp", "jacobian": "SNESJacobianEval", "function": "SNESFunctionEval"})
    out = {}
    for key, name in names.items():
        ev = _EVENTS.get(key) if key in EVENT_NAMES else None
        try:
            info = (ev or PETSc.Log.Event(name)).getPerfInfo()
        except PETSc.Error:  # logging not begun
            return {}
        out[key] = (int(info["count"]), float(info["time"]))
    return out


def check_options(prefixes=("ncd_", "ncd_descent_", "ncd_moduli_")):
    """Let PETSc read the options of ncdtruss's solvers now, so that a bad value (``-ncd_snes_rtol
    abc``) is an input error before the run, not a failure inside it. PETSc prints what it
    rejected; the error here says which options were given."""
    from .errors import InputError

    PETSc = get_petsc()
    objs = []
    try:
        snes = PETSc.SNES().create(comm=PETSc.COMM_SELF)
        objs.append(snes)
        snes.setOptionsPrefix(prefixes[0])
        snes.setFromOptions()
        for p in prefixes[1:]:
            ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
            objs.append(ksp)
            ksp.setOptionsPrefix(p)
            ksp.setFromOptions()
    except PETSc.Error as e:
        given = " ".join(f"-{k}" + (f" {v}" if v else "") for k, v in PETSc.Options().getAll().items())
        raise InputError(f"PETSc rejected the options {given!r} (error {e.ierr}; PETSc's message is above)") from None
    finally:
        for o in objs:
            o.destroy()


def unused_options():
    """The options in PETSc's database that no PETSc object has read (``PetscOptionsLeftGet``),
    as ``-name`` strings; None when the PETSc library cannot be asked."""
    import ctypes

    PETSc = get_petsc()
    try:
        path = next(line.split()[-1] for line in open("/proc/self/maps") if "libpetsc" in line)
        lib = ctypes.CDLL(path)
    except (OSError, StopIteration):
        return None
    pint = ctypes.c_int if PETSc.IntType().itemsize == 4 else ctypes.c_int64
    n = pint()
    names, values = ctypes.POINTER(ctypes.c_char_p)(), ctypes.POINTER(ctypes.c_char_p)()
    if lib.PetscOptionsLeftGet(None, ctypes.byref(n), ctypes.byref(names), ctypes.byref(values)) != 0:
        return None
    out = ["-" + names[k].decode() for k in range(n.value)]
    lib.PetscOptionsLeftRestore(None, ctypes.byref(n), ctypes.byref(names), ctypes.byref(values))
    return out


# options ncdtruss itself put in the database (not the user's: never warned about)
OWN_OPTIONS = set()


def warn_unused_options(stream=None) -> list:
    """Print one warning naming the options no solver read (misspelled, or without the
    ``ncd_`` prefix), but those ncdtruss set itself (:data:`OWN_OPTIONS`); returns them."""
    left = [o for o in unused_options() or [] if o.lstrip("-") not in OWN_OPTIONS]
    if left:
        stream = stream or sys.stderr
        hints = [f"{o} (ncdtruss's solvers read -ncd_{o.lstrip('-')})" if not o.startswith("-ncd_") else o
                 for o in left]
        print(f"ncdtruss: warning: PETSc option(s) never used: {', '.join(hints)}; a misspelling? "
              "`-help` lists the options each solver reads", file=stream)
    return left


def has_coo():
    """COO assembly (Mat.setPreallocationCOO/setValuesCOO) exists from petsc4py 3.23.5."""
    PETSc = get_petsc()
    return hasattr(PETSc.Mat, "setPreallocationCOO") and hasattr(PETSc.Mat, "setValuesCOO")


def petsc_version():
    PETSc = get_petsc()
    return ".".join(str(v) for v in PETSc.Sys.getVersion())


if __name__ == "__main__":  # used by the Makefile: is petsc4py importable here?
    import_petsc4py()
