"""Configuration: TOML files mapped onto typed dataclasses with the paper's defaults.

Every key is typed and range-checked; an unknown key or a bad value raises
:class:`~ncdtruss.errors.InputError` naming the key (``load.increments``) and what is
allowed, with the nearest valid key suggested for a misspelling.

Defaults (docs/model.md §17): λ = 0.5, C = 1.1, c0 = 1, ax = ay = 1, 10 × 10 cells, stress
control 0 → σ_c → 0 with σ_c = −0.015 c0/ax and 100 increments per branch, scheme
``event`` (the exact one: relaxed at 100 increments per branch is ~24% off its converged
answer in residual strain on the default specimen; docs/accuracy.md), S = 0.005.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import sys
from dataclasses import dataclass, field
from typing import List, Optional

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .errors import InputError

SCHEMES = ("staggered", "relaxed", "event")
CONTROLS = ("stress", "strain")
REATTACH = ("immediate", "after_leaving")
STRESS_UNITS = ("raw", "normalized")
LINEAR = ("auto", "lu", "mumps", "gamg")
ENGINES = ("auto", "snes")
SERIES_FORMATS = ("xdmf", "vtu")
# fields of the time series: point fields, then cell (bond) fields
SERIES_FIELDS = ("displacement", "particle_id", "boundary", "net_force",
                 "axial_force", "strain", "d0", "born", "attached")


@dataclass
class SpecimenConfig:
    """The specimen (docs/model.md §2–3)."""
    nx: int = 10                 # cells in x (periodic direction)
    ny: int = 10                 # cells in y (loading direction)
    ax: float = 1.0              # cell width
    ay: float = 1.0              # cell height
    disorder: float = 0.5        # λ in [0, 1]
    connectivity: float = 1.1    # C: R = C sqrt(ax² + ay²)
    seed: int = 0                # seed of the position draws
    index: int = -1              # >= 0: specimen `index` of the ensemble seeded by `seed`
                                 # (draws from SeedSequence(seed).spawn(...)[index])
    positions: str = ""          # CSV/NPZ file of particle positions instead of generating
    network: str = ""            # a mesh file (any format meshio reads: .vtu, .xdmf, .msh, ...) whose
                                 # points and line cells are the particles and the initial bonds
                                 # (docs/model.md, "Networks of one's own"); ax, ay still set R
    min_distance: float = 1e-3   # hard-core exclusion, in units of min(ax, ay): no two
                                 # particles closer (redrawn at generation; an error for a file)


@dataclass
class MaterialConfig:
    c0: float = 1.0              # bond stiffness EA (force units)
    detach_strain: float = 0.005  # S: a bond with strain above S detaches


@dataclass
class LoadConfig:
    control: str = "stress"      # "stress" (the paper's) or "strain"
    targets: Optional[List[float]] = None  # load history; default by control
    increments: int = 100        # increments per branch of the history
    stress_units: str = "raw"    # stress targets in c0/ax ("raw") or in V_f E ("normalized")

    def resolved_targets(self) -> List[float]:
        if self.targets is not None:
            return list(self.targets)
        return [0.0, -0.015, 0.0] if self.control == "stress" else [0.0, -0.03, 0.0]


@dataclass
class SchemeConfig:
    name: str = "event"          # "event" (exact event loads, the default), "relaxed" (re-solve and update
                                 # until nothing detaches, per increment) or "staggered" (the paper's)
    reattach: str = "immediate"  # "immediate" (literal eq 17) or "after_leaving"
    max_rounds: int = 10000      # bound on update rounds at one load (relaxed, event)
    max_step: float = 0.05       # event: largest load step along the path, as a fraction of the branch
    load_tol: float = 1e-9       # event: tolerance on the event load, as a fraction of the branch
    max_events: int = 1000000    # budget: detachments + attachments after which the run ends (outcome
                                 # "budget", records kept); 0: no limit
    max_seconds: float = 0.0     # budget: wall seconds after which the run ends the same way; 0: no limit


@dataclass
class SolverConfig:
    max_halvings: int = 6        # load-step halvings before the continuation
    runaway_strain: float = 0.1  # |ε22| above this along a flow ends the run as runaway
    continuation_steps: int = 20000  # bound on damped descent steps at one load
    linear: str = "auto"         # linear solver: "lu" (PETSc's, serial), "mumps", "gamg" (GMRES +
                                 # smoothed-aggregation AMG, rigid-body near-null space, MUMPS
                                 # fallback), "auto": LU up to 4000 unknowns, MUMPS up to direct_max_dofs, GAMG above
                                 # (MUMPS instead of LU on several MPI ranks)
    direct_max_dofs: int = 500000  # "auto": largest system solved directly (~500 x 500 particles)
    engine: str = "auto"         # "auto": the event scheme of a serial run with a direct solve goes through
                                 # the batch engine (ncdtruss.batch; ensembles batch their specimens);
                                 # "snes": always the scalar path (SNES, every -ncd_snes_* option)


@dataclass
class OutputConfig:
    dir: str = "output/run"      # where records go (overridden by -o)
    write: List[str] = field(default_factory=list)   # time series: any of "xdmf", "vtu"
    every: int = 1               # write every k-th state (the first and last always)
    topology_changes: bool = False  # also write every state whose bond set changed
    fields: List[str] = field(default_factory=list)  # fields to write (empty: all)
    checkpoint_every: int = 0    # checkpoint every N increments (0: never); see --restart
    flush_seconds: float = 30.0  # rewrite the records this often while running (0: at the end only)


@dataclass
class Config:
    specimen: SpecimenConfig = field(default_factory=SpecimenConfig)
    material: MaterialConfig = field(default_factory=MaterialConfig)
    load: LoadConfig = field(default_factory=LoadConfig)
    scheme: SchemeConfig = field(default_factory=SchemeConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def validate(self) -> "Config":
        s, m, ld, sc, so = self.specimen, self.material, self.load, self.scheme, self.solver
        _check(s.nx >= 2, "specimen.nx", s.nx, "an integer >= 2 (and large enough that R < L/2)")
        _check(s.ny >= 2, "specimen.ny", s.ny, "an integer >= 2")
        _check(s.ax > 0 and math.isfinite(s.ax), "specimen.ax", s.ax, "a positive number")
        _check(s.ay > 0 and math.isfinite(s.ay), "specimen.ay", s.ay, "a positive number")
        _check(0.0 <= s.disorder <= 1.0, "specimen.disorder", s.disorder, "a number in [0, 1]")
        _check(0 <= s.min_distance < 0.5 and math.isfinite(s.min_distance), "specimen.min_distance",
               s.min_distance, "a fraction of min(ax, ay) in [0, 0.5)")
        _check(s.seed >= 0, "specimen.seed", s.seed, "an integer >= 0")
        _check(s.index >= -1, "specimen.index", s.index, "-1 (a lone specimen) or an ensemble index >= 0")
        _check(s.connectivity > 0 and math.isfinite(s.connectivity), "specimen.connectivity",
               s.connectivity, "a positive number")
        radius = s.connectivity * math.hypot(s.ax, s.ay)
        _check(not (s.positions and s.network), "specimen.network", s.network,
               "either specimen.positions or specimen.network, not both")
        if not s.positions and not s.network and not radius < s.nx * s.ax / 2:
            raise InputError(f"specimen.connectivity = {s.connectivity!r} with specimen.nx = {s.nx!r} is not "
                             f"allowed: the interaction radius R = connectivity * sqrt(ax^2 + ay^2) = {radius:.4g} "
                             f"must be below half the period L/2 = nx * ax / 2 = {s.nx * s.ax / 2:.4g} (a pair would "
                             f"see two images of each other); use specimen.connectivity < "
                             f"{s.nx * s.ax / 2 / math.hypot(s.ax, s.ay):.4g} or specimen.nx > {2 * radius / s.ax:.4g}")
        _check(m.c0 > 0 and math.isfinite(m.c0), "material.c0", m.c0, "a positive number")
        _check(m.detach_strain > 0 and math.isfinite(m.detach_strain), "material.detach_strain",
               m.detach_strain, "a positive number")
        _check(ld.control in CONTROLS, "load.control", ld.control, f"one of {CONTROLS}")
        _check(ld.stress_units in STRESS_UNITS, "load.stress_units", ld.stress_units, f"one of {STRESS_UNITS}")
        _check(ld.increments >= 1, "load.increments", ld.increments, "an integer >= 1")
        t = ld.resolved_targets()
        _check(len(t) >= 2, "load.targets", t, "a list of at least two load levels, starting at 0")
        _check(all(math.isfinite(v) for v in t), "load.targets", t, "finite numbers")
        _check(t[0] == 0.0, "load.targets", t, "a history that starts at 0 (the stress-free state)")
        _check(all(a != b for a, b in zip(t, t[1:])), "load.targets", t,
               "successive targets that differ (each branch must move the load)")
        _check(sc.name in SCHEMES, "scheme.name", sc.name, f"one of {SCHEMES}")
        _check(sc.reattach in REATTACH, "scheme.reattach", sc.reattach, f"one of {REATTACH}")
        _check(sc.max_rounds >= 1, "scheme.max_rounds", sc.max_rounds, "an integer >= 1")
        _check(0 < sc.max_step <= 1, "scheme.max_step", sc.max_step, "a fraction of the branch in (0, 1]")
        _check(0 < sc.load_tol < sc.max_step, "scheme.load_tol", sc.load_tol,
               "a fraction of the branch in (0, scheme.max_step)")
        _check(sc.max_events >= 0, "scheme.max_events", sc.max_events, "an integer >= 0 (0: no limit)")
        _check(sc.max_seconds >= 0 and math.isfinite(sc.max_seconds), "scheme.max_seconds", sc.max_seconds,
               "a number of seconds >= 0 (0: no limit)")
        _check(so.max_halvings >= 0, "solver.max_halvings", so.max_halvings, "an integer >= 0")
        _check(so.runaway_strain > 0, "solver.runaway_strain", so.runaway_strain, "a positive number")
        o = self.output
        _check(all(w in SERIES_FORMATS for w in o.write), "output.write", o.write,
               f"a list of formats from {SERIES_FORMATS}")
        _check(o.every >= 1, "output.every", o.every, "an integer >= 1")
        _check(o.checkpoint_every >= 0, "output.checkpoint_every", o.checkpoint_every, "an integer >= 0")
        _check(o.flush_seconds >= 0 and math.isfinite(o.flush_seconds), "output.flush_seconds",
               o.flush_seconds, "a number of seconds >= 0")
        _check(all(f in SERIES_FIELDS for f in o.fields), "output.fields", o.fields,
               f"a list of fields from {SERIES_FIELDS}")
        _check(so.linear in LINEAR, "solver.linear", so.linear, f"one of {LINEAR}")
        _check(so.engine in ENGINES, "solver.engine", so.engine, f"one of {ENGINES}")
        _check(so.direct_max_dofs >= 0, "solver.direct_max_dofs", so.direct_max_dofs, "an integer >= 0")
        _check(so.continuation_steps >= 0, "solver.continuation_steps", so.continuation_steps, "an integer >= 0")
        return self

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["load"]["targets"] = self.load.resolved_targets()
        return d

    def to_toml(self) -> str:
        lines = ["# ncdtruss configuration (written by ncdtruss; `ncdtruss run THIS_FILE` repeats the run)"]
        for sec, vals in self.to_dict().items():
            lines.append(f"\n[{sec}]")
            for k, v in vals.items():
                lines.append(f"{k} = {_toml_value(v)}")
        return "\n".join(lines) + "\n"


# the allowed values of the keys that take one of a few names
CHOICES = {"load.control": CONTROLS, "load.stress_units": STRESS_UNITS, "scheme.name": SCHEMES,
           "scheme.reattach": REATTACH, "solver.linear": LINEAR, "solver.engine": ENGINES, "output.write": SERIES_FORMATS,
           "output.fields": SERIES_FIELDS}


def describe_keys(width: int = 88) -> str:
    """Every configuration key with its default (and its allowed names), section by
    section, for ``--help`` (written from the dataclasses: it cannot miss a key)."""
    import textwrap

    cfg = Config()
    lines = []
    for sec, cls in _section_classes().items():
        items = []
        for f in dataclasses.fields(cls):
            key = f"{sec}.{f.name}"
            if key == "load.targets":
                items.append("targets=[0,-0.015,0] (stress) or [0,-0.03,0] (strain)")
                continue
            v = getattr(getattr(cfg, sec), f.name)
            text = f"{f.name}={_toml_value(v)}"
            if key in CHOICES:
                text += " (" + ("|" if not isinstance(v, list) else ",").join(CHOICES[key]) + ")"
            items.append(text)
        body = textwrap.wrap("  ".join(items), width - 13, break_on_hyphens=False, break_long_words=False)
        lines.append(f"  {'[' + sec + ']':11s}" + body[0])
        lines += [" " * 13 + b for b in body[1:]]
    return "\n".join(lines)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


def is_number(text) -> bool:
    """Whether ``text`` reads as a number (for telling values from options and headers)."""
    try:
        float(text)
        return True
    except ValueError:
        return False


def _check(ok, key, value, allowed):
    if not ok:
        raise InputError(f"{key} = {value!r} is not allowed: expected {allowed}")


def _section_classes():
    return {"specimen": SpecimenConfig, "material": MaterialConfig, "load": LoadConfig,
            "scheme": SchemeConfig, "solver": SolverConfig, "output": OutputConfig}


def _suggest(name, options):
    m = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f"; did you mean {m[0]!r}?" if m else f"; valid keys: {', '.join(options)}"


def _coerce(key, value, ftype):
    """Convert a TOML/CLI value to the field's type, or raise naming the key."""
    t = str(ftype)
    try:
        if t in ("int", "<class 'int'>"):
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            if isinstance(value, str):
                value = int(value)
            return int(value)
        if t in ("float", "<class 'float'>"):
            if isinstance(value, bool):
                raise ValueError
            return float(value)
        if t in ("bool", "<class 'bool'>"):
            if isinstance(value, str) and value.lower() in ("true", "false"):
                return value.lower() == "true"
            if not isinstance(value, bool):
                raise ValueError
            return value
        if "List[str]" in t:
            if isinstance(value, str):
                value = [v.strip() for v in value.strip("[]").split(",") if v.strip()]
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ValueError
            return list(value)
        if t in ("str", "<class 'str'>"):
            if not isinstance(value, str):
                raise ValueError
            return value
        if "List[float]" in t:
            if isinstance(value, str):
                value = [float(v) for v in value.strip("[]").split(",") if v.strip()]
            if not isinstance(value, (list, tuple)) or any(isinstance(v, bool) for v in value):
                raise ValueError
            return [float(v) for v in value]
    except (TypeError, ValueError):
        pass
    else:
        return value
    kind = {"int": "an integer", "float": "a number", "str": "a string", "bool": "true or false",
            "typing.List[str]": "a list of strings"}.get(
        t.replace("<class '", "").replace("'>", ""), "a list of numbers")
    raise InputError(f"{key} = {value!r} is not allowed: expected {kind}")


def from_dict(data: dict, base: Optional[Config] = None, source: str = "configuration") -> Config:
    cfg = base if base is not None else Config()
    classes = _section_classes()
    for sec, vals in data.items():
        if sec not in classes:
            raise InputError(f"{source}: unknown section [{sec}]{_suggest(sec, classes)}")
        if not isinstance(vals, dict):
            raise InputError(f"{source}: [{sec}] must be a table of keys")
        obj = getattr(cfg, sec)
        fields = {f.name: f.type for f in dataclasses.fields(classes[sec])}
        for k, v in vals.items():
            if k not in fields:
                raise InputError(f"{source}: unknown key {sec}.{k}{_suggest(k, fields)}")
            setattr(obj, k, _coerce(f"{sec}.{k}", v, fields[k]))
    return cfg


def load(path: Optional[str] = None, overrides: Optional[List[str]] = None) -> Config:
    """Read a TOML file (or the defaults), apply ``section.key=value`` overrides, validate."""
    cfg = Config()
    if path:
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise InputError(f"configuration file {path!r}: no such file") from None
        except tomllib.TOMLDecodeError as e:
            raise InputError(f"configuration file {path!r}: not valid TOML ({e})") from None
        cfg = from_dict(data, cfg, source=path)
    for item in overrides or []:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise InputError(f"--set {item!r}: expected section.key=value, e.g. specimen.disorder=0.3")
        key, raw = item.split("=", 1)
        sec, k = key.strip().split(".", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # bare strings: scheme.name=staggered
        cfg = from_dict({sec: {k: value}}, cfg, source="--set")
    return cfg.validate()
