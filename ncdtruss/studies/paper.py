"""``ncdtruss paper``: regenerate the paper's results (Figs 5–8), the S / σ_c calibration
scan, and a results page that checks the paper's claims against them.

Everything is computed from runs made here (ensembles are resumable: re-running the
command reuses finished specimens) and written to DIR (default ``output/paper``):

* ``fig5.png`` + ``fig5.csv`` — one λ = 0.5 specimen through loading and unloading, the
  stages A–E marked, configuration pictures at the stages;
* ``fig6.png`` + ``fig6_*.csv`` — ensemble-mean stress–strain curves for λ = 0.2 … 0.8,
  stress control (the paper's) and strain control (so every λ has a full curve), with
  outcome counts per λ;
* ``fig7.png`` + ``fig7.csv`` — ⟨E22⟩ and ⟨M⟩ at t = 0 against λ;
* ``fig8.png`` + ``fig8.csv`` — plastic energy against detachments for several λ, and
  residual strain against attachments at λ = 0.6, over a scan of peak loads;
* ``calibration.png`` + ``calibration.csv`` — S under both readings of σ_c and both
  re-attach rules, scored against the paper's description of Fig. 5;
* ``results.md`` — the page, with the claims table; ``--docs`` also copies it to
  ``docs/results.md`` with the figures in ``docs/img/paper/``.

``--quick`` runs the same pipeline with few specimens (for CI and tests).
"""
from __future__ import annotations

import copy
import math
import os
import shutil
import sys
import time

import numpy as np

from ..outcomes import COMPLETED, RUNAWAY
from .analysis import stages, unloading_metrics

STRESS_LAMBDAS = [0.2, 0.4, 0.6, 0.8]
MODULI_LAMBDAS = [round(0.1 * k, 1) for k in range(11)]
PEAKS = [-0.005, -0.0075, -0.01, -0.0125, -0.015]
CAL_S = [0.002, 0.003, 0.005, 0.0075, 0.01, 0.02, 0.04]
CAL_READINGS = ("raw", "normalized")
CAL_RULES = ("immediate", "after_leaving")
STRAIN_PEAK = -0.03


class Plan:
    def __init__(self, quick: bool):
        self.quick = quick
        self.n_ens = 4 if quick else 200          # Fig 6 (both controls)
        self.n_moduli = 10 if quick else 200      # Fig 7
        self.n_peaks = 3 if quick else 50         # Fig 8
        self.n_cal = 2 if quick else 20           # calibration
        self.cal_s = [0.003, 0.005, 0.02] if quick else CAL_S
        self.peaks = [-0.0075, -0.015] if quick else PEAKS


# -- the pieces ------------------------------------------------------------------------
def _ens(base, lambdas, n, root, jobs, petsc_args, keep_records=True):
    from .ensemble import run_ensemble

    return run_ensemble(base, lambdas, n, root, jobs=jobs, petsc_args=petsc_args, progress=sys.stderr.isatty(),
                        log=None, keep_records=keep_records)


def fig5(out, base):
    """One λ = 0.5 specimen: the lone specimen of the default seed (``ncdtruss run`` at
    the defaults draws the same one)."""
    from ..io.files import table_csv, atomic_write
    from ..execute import run
    from ..io.series import SeriesWriter

    cfg = copy.deepcopy(base)
    cfg.specimen.disorder = 0.5
    run_dir = os.path.join(out, "fig5_run")
    writer = SeriesWriter(run_dir, formats=("vtu",))  # every state: cheap for one 100-particle specimen
    res = run(cfg.validate(), observers=[writer])
    rec = res.records
    st = stages(rec)
    atomic_write(os.path.join(out, "fig5.csv"), table_csv(
        {c: rec[c] for c in ("state", "branch", "load", "sigma22", "sigma22_norm", "eps11", "eps22", "bonds",
                             "detachments", "attachments")},
        [f"Fig. 5: one lambda = 0.5 specimen, seed {cfg.specimen.seed}; stages (state): " +
         ", ".join(f"{k}={v}" for k, v in st.items())]))
    from ..io.files import write_run

    write_run(res, run_dir, cfg)
    pictures = {}
    try:
        from ..io.render import render

        for name, s in st.items():
            pngs = render(run_dir, states=str(s), color="force", size=(700, 560),
                          outdir=os.path.join(out, "fig5_stages"))
            if pngs:
                pictures[name] = pngs[0]
    except Exception as e:  # noqa: BLE001 - plots alone if rendering is unavailable
        print(f"ncdtruss paper: configuration pictures skipped ({type(e).__name__}: {e})", file=sys.stderr)
    return res, st, pictures


def moduli_table(n, lambdas, seed=0, nx=10, ny=10, connectivity=1.1, c0=1.0):
    """⟨E22⟩, ⟨ν⟩, ⟨M⟩ at t = 0 for ``n`` specimens per λ (one LU each, no load path)."""
    from ..bonds import initial_bonds, interaction_radius
    from ..moduli import normalization
    from ..driver import specimen_seed
    from ..moduli import initial_moduli
    from ..specimen import generate

    vfe = normalization(connectivity, 1.0, 1.0, c0)
    radius = interaction_radius(connectivity, 1.0, 1.0)
    rows = {k: [] for k in ("lambda", "n", "n_defined", "E22_mean", "E22_sem", "E22_norm_mean", "nu_mean",
                            "nu_sem", "M_mean", "M_sem")}
    for lam in lambdas:
        e, nu, m = [], [], []
        for k in range(n):  # (serial: one LU of a 200-unknown matrix each, ~5 ms)
            sp = generate(nx, ny, lam, specimen_seed(seed, k), 1.0, 1.0, 1e-3)
            b = initial_bonds(sp.positions, sp.period0, radius)
            a, v = initial_moduli(sp, b, c0)
            e.append(a)
            nu.append(v)
            m.append(len(b))
        m = np.array(m, float)
        # E22 and nu are undefined (NaN) when the t = 0 tangent has a floppy mode that the
        # vertical load excites (a top-row particle held by collinear bonds only)
        ok = np.isfinite(e) & np.isfinite(nu)
        e, nu = np.array(e)[ok], np.array(nu)[ok]
        sq, sd = math.sqrt(max(len(e), 1)), math.sqrt(n)
        for key, v in (("lambda", lam), ("n", n), ("n_defined", int(ok.sum())), ("E22_mean", e.mean()),
                       ("E22_sem", e.std(ddof=1) / sq), ("E22_norm_mean", e.mean() / vfe),
                       ("nu_mean", nu.mean()), ("nu_sem", nu.std(ddof=1) / sq),
                       ("M_mean", m.mean()), ("M_sem", m.std(ddof=1) / sd)):
            rows[key].append(v)
    return rows


def calibration(out, base, plan, jobs, petsc_args):
    """Scan S × reading of σ_c × re-attach rule at λ = 0.5; score against Fig. 5's description."""
    from .store import read_specimen

    rows = {k: [] for k in ("S", "reading", "reattach", "n", "completed", "runaway", "nu0", "det_loading",
                            "att_loading", "secant_ratio_at_peak", "unloading_modulus_ratio", "residual_eps22",
                            "peak_eps22", "residual_over_peak", "det_end_unloading", "plastic_poisson", "score",
                            "criteria")}
    for reading in CAL_READINGS:
        for rule in CAL_RULES:
            for S in plan.cal_s:
                cfg = copy.deepcopy(base)
                cfg.material.detach_strain = S
                cfg.load.stress_units = reading
                cfg.scheme.reattach = rule
                root = os.path.join(out, "calibration", f"{reading}_{rule}_S{S:g}")
                _ens(cfg, [0.5], plan.n_cal, root, jobs, petsc_args)
                mets, outs, nus, pp = [], [], [], []
                for k in range(plan.n_cal):
                    got = read_specimen(root, 0.5, k)
                    if got is None:
                        continue
                    s, rec = got
                    outs.append(s["outcome"])
                    nus.append(s.get("nu", math.nan))
                    if s["outcome"] == COMPLETED and rec is not None:
                        mt = unloading_metrics(rec, s["E22"])
                        mt["residual_eps22"] = s["residual_eps22"]
                        mets.append(mt)
                        pp.append(s.get("plastic_poisson", math.nan))

                def mean(key):
                    v = [m[key] for m in mets if key in m]
                    return float(np.mean(v)) if v else math.nan

                comp = outs.count(COMPLETED)
                res, peak = mean("residual_eps22"), mean("peak_eps22")
                crit = {
                    "completes": comp >= 0.5 * len(outs),
                    "yield (stiffness drop)": mean("secant_ratio_at_peak") < 0.9,
                    "attachments during loading": mean("att_loading") > 0,
                    "elastic unloading, same modulus": abs(mean("unloading_modulus_ratio") - 1) < 0.2,
                    "clear residual strain": abs(res) > 0.2 * abs(peak) if peak == peak else False,
                    "detachments at end of unloading": mean("detachments_end_of_unloading") > 0,
                }
                score = sum(bool(v) for v in crit.values())
                for key, v in (("S", S), ("reading", reading), ("reattach", rule), ("n", len(outs)),
                               ("completed", comp), ("runaway", outs.count(RUNAWAY)),
                               ("nu0", float(np.mean(nus)) if nus else math.nan),
                               ("det_loading", mean("detachments_loading")), ("att_loading", mean("attachments_loading")),
                               ("secant_ratio_at_peak", mean("secant_modulus_ratio_at_peak")),
                               ("unloading_modulus_ratio", mean("unloading_modulus_ratio")),
                               ("residual_eps22", res), ("peak_eps22", peak),
                               ("residual_over_peak", res / peak if peak else math.nan),
                               ("det_end_unloading", mean("detachments_end_of_unloading")),
                               ("plastic_poisson", float(np.nanmean(pp)) if pp else math.nan),
                               ("score", score),
                               ("criteria", ";".join(k for k, v in crit.items() if v) or "-")):
                    rows[key].append(v)
    return rows


# -- figures ---------------------------------------------------------------------------
def _figure(*size):
    from matplotlib.figure import Figure

    return Figure(figsize=size, dpi=120, layout="constrained")


def plot_fig5(path, res, st, pictures):
    rec = res.records
    fig = _figure(11, 5.2 if not pictures else 8.5)
    if pictures:
        gs = fig.add_gridspec(2, max(len(pictures), 1), height_ratios=[1.4, 1])
        ax = fig.add_subplot(gs[0, :])
    else:
        ax = fig.add_subplot(1, 1, 1)
    ax.plot(-rec["eps22"], -rec["sigma22_norm"], "-", lw=1.2, color="C0", label=r"$-\sigma_{22}$ vs $-\varepsilon_{22}$")
    ax.plot(rec["eps11"], -rec["sigma22_norm"], "-", lw=1.0, color="C1", label=r"$-\sigma_{22}$ vs $\varepsilon_{11}$")
    for name, s in st.items():
        ax.plot(-rec["eps22"][s], -rec["sigma22_norm"][s], "o", color="k", ms=5)
        ax.annotate(name, (-rec["eps22"][s], -rec["sigma22_norm"][s]), textcoords="offset points", xytext=(6, 4))
    ax.set_xlabel("true strain")
    ax.set_ylabel(r"$-\sigma_{22}\ /\ V_f E$")
    ax.set_title(f"Fig. 5: one specimen, lambda = 0.5 ({res.summary['outcome']}; "
                 f"{res.summary['detachments']} detachments, {res.summary['attachments']} attachments)")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    if pictures:
        import matplotlib.image as mpimg

        for k, (name, png) in enumerate(pictures.items()):
            a = fig.add_subplot(gs[1, k])
            a.imshow(mpimg.imread(png))
            a.set_axis_off()
            a.set_title(f"{name} (state {st[name]})", fontsize=9)
    fig.savefig(path)


def plot_fig6(path, tables_stress, tables_strain):
    fig = _figure(11, 4.8)
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for k, lam in enumerate(sorted(tables_stress["histories"])):
        h = tables_stress["histories"][lam]
        s = tables_stress["summary"]
        i = s["lambda"].index(lam)
        full = h["n"] == h["n"].max()  # levels every specimen with records reached
        a1.plot(-h["eps22_mean"][full], -h["sigma22_norm_mean"][full], color=f"C{k}",
                label=f"lambda {lam:.1f}: {s['n_completed'][i]} compl., {s['n_runaway'][i]} runaway of {s['n'][i]}")
        some = h["n"] >= max(3, 0.1 * s["n"][i])  # faint: the survivors, while there are enough of them
        if (some & ~full).any():
            a1.plot(-h["eps22_mean"][some], -h["sigma22_norm_mean"][some], color=f"C{k}", alpha=0.3, lw=0.8)
        h2 = tables_strain["histories"].get(lam)
        if h2:
            s2 = tables_strain["summary"]
            i2 = s2["lambda"].index(lam)
            a2.plot(-h2["eps22_mean"], -h2["sigma22_norm_mean"], color=f"C{k}",
                    label=f"lambda {lam:.1f}: {s2['n_completed'][i2]} of {s2['n'][i2]} completed")
    a1.set_title("stress control (the paper's): mean over all specimens\n(faint: mean over the survivors, "
                 "while >= 10% survive)")
    a2.set_title("strain control 0 -> -0.03 -> 0, same specimens\n(back at zero strain the specimen is in tension)")
    for a in (a1, a2):
        a.set_xlabel(r"$-\langle\varepsilon_{22}\rangle$")
        a.set_ylabel(r"$-\langle\sigma_{22}\rangle / V_f E$")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.savefig(path)


def plot_fig7(path, mod):
    fig = _figure(9, 4)
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    lam = np.array(mod["lambda"])
    a1.errorbar(lam, mod["E22_norm_mean"], yerr=np.array(mod["E22_sem"]) / (np.array(mod["E22_mean"]) /
                np.array(mod["E22_norm_mean"])), fmt="o-")
    a1.set_ylabel(r"$\langle E_{22}\rangle / V_f E$ at t = 0")
    a2.errorbar(lam, mod["M_mean"], yerr=mod["M_sem"], fmt="s-", color="C1")
    a, b = np.polyfit(lam, mod["M_mean"], 1)
    a2.plot(lam, a * lam + b, "k--", lw=0.8, label=f"linear fit: {a:.1f} lambda + {b:.1f}")
    a2.set_ylabel(r"$\langle M\rangle$ at t = 0")
    a2.legend()
    for ax in (a1, a2):
        ax.set_xlabel("lambda")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Fig. 7: initial modulus and number of bonds ({mod['n'][0]} specimens per lambda)")
    fig.savefig(path)


def plot_fig8(path, f8):
    fig = _figure(10, 4.2)
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    sp = f8.get("specimens")
    for k, lam in enumerate(sorted(set(f8["lambda"]))):
        m = np.array(f8["lambda"]) == lam
        x = np.array(f8["det_mean"])[m]
        y = np.array(f8["Wp_mean"])[m]
        if sp:
            q = np.array(sp["lambda"]) == lam
            a1.plot(np.array(sp["detachments"])[q], np.array(sp["plastic_energy"])[q], ".", color=f"C{k}",
                    alpha=0.25, ms=3)
            if lam == 0.6:
                a2.plot(np.array(sp["attachments"])[q], -np.array(sp["residual_eps22"])[q], ".", color=f"C{k}",
                        alpha=0.25, ms=3)
        a1.plot(x, y, "o-", color=f"C{k}", label=f"lambda {lam:.1f}")
        if lam == 0.6:
            a2.plot(np.array(f8["att_mean"])[m], -np.array(f8["res_eps22_mean"])[m], "o-", color=f"C{k}",
                    label=r"$-\langle\varepsilon_{22}^{res}\rangle$")
            a2.plot(np.array(f8["att_mean"])[m], np.array(f8["res_eps11_mean"])[m], "s--", color=f"C{k}",
                    label=r"$\langle\varepsilon_{11}^{res}\rangle$")
    a1.set_xlabel(r"$\langle$cumulative detachments$\rangle$")
    a1.set_ylabel(r"$\langle W_p\rangle$ [c0 ax]")
    a1.set_title("a) plastic energy vs detachments\n(dots: specimens; lines: means per peak load)")
    a2.set_xlabel(r"$\langle$cumulative attachments$\rangle$")
    a2.set_ylabel("residual strain")
    a2.set_title("b) residual strain vs attachments, lambda = 0.6")
    for a in (a1, a2):
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.savefig(path)


def plot_calibration(path, cal):
    fig = _figure(10, 4.2)
    axs = [fig.add_subplot(1, 2, k + 1) for k in range(2)]
    for a, reading in zip(axs, CAL_READINGS):
        for k, rule in enumerate(CAL_RULES):
            m = [(r == reading and q == rule) for r, q in zip(cal["reading"], cal["reattach"])]
            S = np.array(cal["S"])[m]
            a.plot(S, np.array(cal["score"])[m], "o-", color=f"C{k}", label=f"{rule}: criteria met (of 6)")
            a.plot(S, 6 * np.array(cal["completed"])[m] / np.maximum(np.array(cal["n"])[m], 1), "x:", color=f"C{k}",
                   label=f"{rule}: completed fraction x 6")
        a.set_xscale("log")
        a.set_xlabel("S")
        a.set_title(f"sigma_c = -0.015 ({'c0/ax' if reading == 'raw' else 'V_f E'})")
        a.set_ylim(-0.3, 6.3)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle("Calibration: how many of the features of the paper's Fig. 5 a lambda = 0.5 ensemble shows")
    fig.savefig(path)


# -- the command ---------------------------------------------------------------------------
class _Steps:
    """Runs the timed steps of the command: ``timings[name]`` = seconds, one log line each."""

    def __init__(self, log):
        self.log = log
        self.timings = {}

    def __call__(self, name, fn):
        t = time.perf_counter()
        r = fn()
        self.timings[name] = time.perf_counter() - t
        if self.log:
            self.log(f"  {name:28s} {self.timings[name]:7.1f} s")
        return r


def _fig5_step(out, base, step):
    res5, st5, pics = step("Fig. 5", lambda: fig5(out, base))
    plot_fig5(os.path.join(out, "fig5.png"), res5, st5, pics)
    return res5, st5


def _fig6_step(out, base, plan, jobs, petsc_args, step):
    """The two Fig. 6 ensembles (stress control, the paper's, and strain control), their
    mean histories as CSV and the figure."""
    from ..io.files import atomic_write, table_csv

    t_stress = step("Fig. 6 stress control", lambda: _ens(base, STRESS_LAMBDAS, plan.n_ens,
                                                           os.path.join(out, "ens_stress"), jobs, petsc_args))
    strain = copy.deepcopy(base)
    strain.load.control, strain.load.targets = "strain", [0.0, STRAIN_PEAK, 0.0]
    t_strain = step("Fig. 6 strain control", lambda: _ens(strain, STRESS_LAMBDAS, plan.n_ens,
                                                           os.path.join(out, "ens_strain"), jobs, petsc_args))
    for name, t in (("stress", t_stress), ("strain", t_strain)):
        for lam, h in t["histories"].items():
            atomic_write(os.path.join(out, f"fig6_{name}_lambda_{lam:.1f}.csv"),
                         table_csv(h, [f"Fig. 6, {name} control, lambda = {lam}: mean history (n = specimens "
                                       "that reached each level)"]))
    plot_fig6(os.path.join(out, "fig6.png"), t_stress, t_strain)
    return t_stress, t_strain


def _fig7_step(out, base, plan, step):
    from ..io.files import atomic_write, table_csv

    mod = step("Fig. 7 moduli", lambda: moduli_table(plan.n_moduli, MODULI_LAMBDAS, base.specimen.seed))
    atomic_write(os.path.join(out, "fig7.csv"), table_csv(mod, ["Fig. 7: initial moduli and bond counts (t = 0)"]))
    plot_fig7(os.path.join(out, "fig7.png"), mod)
    return mod


# Fig. 8's per-specimen columns and the summary.json keys they come from
F8_SPECIMEN_KEYS = (("detachments", "detachments"), ("attachments", "attachments"),
                    ("plastic_energy", "plastic_energy"), ("residual_eps22", "residual_eps22"),
                    ("residual_eps11", "residual_eps11"))
# Fig. 8's mean columns (over the completed specimens of one lambda and peak) and their keys
F8_MEAN_KEYS = (("det_mean", "detachments"), ("att_mean", "attachments"), ("Wp_mean", "plastic_energy"),
                ("res_eps22_mean", "residual_eps22"), ("res_eps11_mean", "residual_eps11"))


def peak_scan(out, base, plan, jobs, petsc_args):
    """Fig. 8's scan of peak loads: one stress-control ensemble (no records kept) per peak
    in ``plan.peaks``. Returns the means per (lambda, peak) over the completed specimens
    and the completed specimens one by one (two tables)."""
    from .store import read_specimen

    f8 = {k: [] for k in ("lambda", "peak", "n", "completed") + tuple(k for k, _ in F8_MEAN_KEYS)}
    f8s = {k: [] for k in ("lambda", "peak") + tuple(k for k, _ in F8_SPECIMEN_KEYS)}
    for pk in plan.peaks:
        cfg = copy.deepcopy(base)
        cfg.load.targets = [0.0, pk, 0.0]
        root = _ensemble_with(os.path.join(out, "ens_stress"), cfg, plan.n_peaks)
        if root is None:     # (a peak of Fig. 6's own cycle reads its stress ensemble: the same runs)
            root = os.path.join(out, "peaks", f"peak_{-pk:g}")
            _ens(cfg, STRESS_LAMBDAS, plan.n_peaks, root, jobs, petsc_args, keep_records=False)
        for lam in STRESS_LAMBDAS:
            got = [read_specimen(root, lam, k, records=False) for k in range(plan.n_peaks)]
            done = [g[0] for g in got if g is not None and g[0]["outcome"] == COMPLETED]
            for key, v in (("lambda", lam), ("peak", pk), ("n", len(got)), ("completed", len(done))):
                f8[key].append(v)
            for key, src in F8_MEAN_KEYS:
                f8[key].append(float(np.mean([d[src] for d in done])) if done else math.nan)
            for d in done:
                f8s["lambda"].append(lam)
                f8s["peak"].append(pk)
                for key, src in F8_SPECIMEN_KEYS:
                    f8s[key].append(d[src])
    return f8, f8s


def _ensemble_with(root, cfg, n):
    """``root`` if the ensemble there was run with ``cfg`` (the same base configuration)
    and has its first ``n`` specimens of every stress λ finished, else None: those runs
    are not made again."""
    from .ensemble import _base_dict
    from .store import read_specimen
    from ..config import load

    def same(c):   # the base configuration, the default targets written out
        c = copy.deepcopy(c)
        c.load.targets = [float(t) for t in c.load.resolved_targets()]
        return _base_dict(c)

    path = os.path.join(root, "ensemble.toml")
    if not os.path.exists(path) or same(load(path)) != same(cfg):
        return None
    if any(read_specimen(root, lam, k, records=False) is None for lam in STRESS_LAMBDAS for k in range(n)):
        return None
    return root


def _fig8_step(out, base, plan, jobs, petsc_args, step):
    """The peak-load scan, its two tables and the figure; returns the means table with the
    specimens table under ``"specimens"``."""
    from ..io.files import atomic_write, table_csv

    f8, f8s = step("Fig. 8 peak-load scan", lambda: peak_scan(out, base, plan, jobs, petsc_args))
    atomic_write(os.path.join(out, "fig8.csv"), table_csv(f8, [
        "Fig. 8: means over the completed specimens at each peak load (sigma_c, c0/ax), per lambda"]))
    atomic_write(os.path.join(out, "fig8_specimens.csv"), table_csv(f8s, [
        "Fig. 8: every completed specimen of the peak-load scan"]))
    f8["specimens"] = f8s
    plot_fig8(os.path.join(out, "fig8.png"), f8)
    return f8


def _calibration_step(out, base, plan, jobs, petsc_args, step):
    from ..io.files import atomic_write, table_csv

    cal = step("calibration scan", lambda: calibration(out, base, plan, jobs, petsc_args))
    atomic_write(os.path.join(out, "calibration.csv"), table_csv(cal, [
        "calibration at lambda = 0.5: S x reading of sigma_c x re-attach rule; score = criteria of the paper's "
        "Fig. 5 description met (of 6)"]))
    plot_calibration(os.path.join(out, "calibration.png"), cal)
    return cal


def _copy_to_docs(out, page):
    """``--docs``: the page as ``docs/results.md``, the figures in ``docs/img/paper/``."""
    from ..io.files import atomic_write

    img = os.path.join("docs", "img", "paper")
    os.makedirs(img, exist_ok=True)
    for f in ("fig5.png", "fig6.png", "fig7.png", "fig8.png", "calibration.png"):
        shutil.copy(os.path.join(out, f), os.path.join(img, f))
    text = open(page).read().replace("](fig", "](img/paper/fig").replace("](calibration", "](img/paper/calibration")
    atomic_write(os.path.join("docs", "results.md"), text)


def _say(line):
    print(line, flush=True)      # one line per step, visible at once through a pipe or a log file


def run_paper(out, quick=False, jobs=1, petsc_args=(), docs=False, log=_say):
    """Every step into ``out``, then the page; returns (path of ``results.md``, wall time in s)."""
    from .. import config as config_mod
    from .aggregate import linfit
    from .results import write_results

    plan = Plan(quick)
    t0 = time.perf_counter()
    os.makedirs(out, exist_ok=True)
    base = config_mod.Config().validate()
    step = _Steps(log)
    res5, st5 = _fig5_step(out, base, step)
    t_stress, t_strain = _fig6_step(out, base, plan, jobs, petsc_args, step)
    mod = _fig7_step(out, base, plan, step)
    f8 = _fig8_step(out, base, plan, jobs, petsc_args, step)
    cal = _calibration_step(out, base, plan, jobs, petsc_args, step)
    wall = time.perf_counter() - t0
    page = write_results(out, res5, st5, t_stress, t_strain, mod, f8, cal, plan, step.timings, wall, jobs, linfit)
    if docs:
        _copy_to_docs(out, page)
    return page, wall
