"""Run time against error for every scheme (docs/accuracy.md; ``make bench-accuracy``).

For one λ = 0.5 specimen (the default) and a small ensemble, every scheme is run at a
range of increments per branch (``staggered``, ``relaxed``) or of load tolerances
(``event``), timed (median of repeats for short runs) and compared with the ``event``
reference at a tight tolerance: relative errors of the residual strains, the plastic
energy, the cumulative detachments and attachments, and the RMS distance between the
stress–strain curves (ε22 along the load path, on the reference's 1600-point grid).
For the ensemble the errors are those of the ensemble means.

Prints the tables, writes ``DIR/work_precision.csv``, the log–log plot
``DIR/work_precision.png`` (error against time, one line per scheme) and
``DIR/unloading_artefact.png`` (the staggered scheme's artefact at the start of
unloading, paper §4.2 item 4).

    python benchmarks/work_precision.py [--quick] [-o output/bench]
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
os.environ.setdefault("OMP_NUM_THREADS", "1")

INCS = [25, 50, 100, 200, 400, 800, 1600]
TOLS = [1e-2, 1e-3, 1e-5, 1e-7, 1e-9]
REF_TOL = 1e-12


def config(scheme, seed=0, inc=100, tol=1e-9):
    from ncdtruss import Config

    c = Config()
    c.specimen.seed = seed
    c.scheme.name = scheme
    c.load.increments = inc
    if scheme == "event":
        c.load.increments = 100  # output points (they do not move the events); the curve needs them
        c.scheme.load_tol = tol
    return c.validate()


def path_coordinate(rec, targets):
    """s = branch + fraction of the branch done, per state."""
    a = np.asarray(targets[:-1])[rec["branch"]]
    z = np.asarray(targets[1:])[rec["branch"]]
    return rec["branch"] + (rec["load"] - a) / (z - a)


def curve(rec, targets, grid):
    """ε22 at the path coordinates ``grid``: linear between states, and a step at an
    avalanche (the first state at its load just before it, the last one at it)."""
    s = path_coordinate(rec, targets)
    last = np.r_[s[1:] != s[:-1], True]
    first = np.r_[True, s[1:] != s[:-1]]
    jump = first & ~last  # loads with more than one state
    xs = np.concatenate([s[last], s[jump] - 1e-12])
    ys = np.concatenate([rec["eps22"][last], rec["eps22"][jump]])
    order = np.argsort(xs, kind="stable")
    return np.interp(grid, xs[order], ys[order])


def timed(cfg, repeats):
    from ncdtruss import run

    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = run(cfg)
        ts.append(time.perf_counter() - t0)
    return r, float(np.median(ts))


def errors(r, ref, grid, ref_curve, targets):
    s, q = r.summary, ref.summary
    out = {}
    for k in ("residual_eps22", "residual_eps11", "plastic_energy"):
        out[k] = abs(s[k] / q[k] - 1.0) if s.get(k) is not None else np.nan
    out["detachments"] = abs(s["detachments"] - q["detachments"]) / q["detachments"]
    out["attachments"] = abs(s["attachments"] - q["attachments"]) / q["attachments"]
    c = curve(r.records, targets, grid)
    out["curve_rms"] = float(np.sqrt(np.mean((c - ref_curve) ** 2)) / np.abs(ref_curve).max())
    return out


def variants(quick):
    incs = [25, 100, 400] if quick else INCS
    tols = [1e-3, 1e-7] if quick else TOLS
    for sch in ("staggered", "relaxed"):
        for n in incs:
            yield sch, f"{n} inc", dict(inc=n)
    for t in tols:
        yield "event", f"tol {t:g}", dict(tol=t)


def single(quick, rows):
    from ncdtruss import run

    ref_cfg = config("event", tol=REF_TOL)
    ref = run(ref_cfg)
    targets = ref_cfg.load.resolved_targets()
    dense = config("event", tol=REF_TOL)
    dense.load.increments = 1600  # output points only: same events
    ref_d = run(dense)
    grid = np.linspace(0, len(targets) - 1, 1601)
    ref_curve = curve(ref_d.records, targets, grid)
    print(f"\nsingle specimen (lambda 0.5, seed 0): reference event tol {REF_TOL:g}: residual eps22 "
          f"{ref.summary['residual_eps22']:.10g}, W_p {ref.summary['plastic_energy']:.10g}, "
          f"{ref.summary['detachments']} detachments")
    for sch, label, kw in variants(quick):
        cfg = config(sch, **kw)
        r, t = timed(cfg, 3 if (kw.get("inc", 0) <= 200) else 1)
        e = errors(r, ref, grid, ref_curve, targets)
        rows.append(dict(case="single", scheme=sch, setting=label, time=t, **e))


def ensemble(quick, rows, n):
    from ncdtruss import run

    refs, means = [], {}
    for seed in range(n):
        refs.append(run(config("event", seed=seed, tol=REF_TOL)).summary)

    def mean(summaries, key):
        return float(np.mean([s[key] for s in summaries]))

    keys = ("residual_eps22", "residual_eps11", "plastic_energy", "detachments", "attachments")
    ref_mean = {k: mean(refs, k) for k in keys}
    print(f"\nensemble of {n} specimens: reference mean residual eps22 {ref_mean['residual_eps22']:.8g}")
    for sch, label, kw in variants(quick):
        ss, t = [], 0.0
        single_err = []
        for seed in range(n):
            t0 = time.perf_counter()
            s = run(config(sch, seed=seed, **kw)).summary
            t += time.perf_counter() - t0
            ss.append(s)
            if s["outcome"] == "completed":
                single_err.append(abs(s["residual_eps22"] / refs[seed]["residual_eps22"] - 1))
        if any(s["outcome"] != "completed" for s in ss):
            rows.append(dict(case="ensemble", scheme=sch, setting=label, time=t, residual_eps22=np.nan))
            continue
        e = {k: abs(mean(ss, k) / ref_mean[k] - 1) for k in keys}
        e["median_single_residual_eps22"] = float(np.median(single_err))
        rows.append(dict(case="ensemble", scheme=sch, setting=label, time=t, **e))


def print_table(rows, case):
    cols = ["residual_eps22", "residual_eps11", "plastic_energy", "detachments", "attachments"]
    extra = "curve_rms" if case == "single" else "median_single_residual_eps22"
    print(f"\n{'scheme':10s} {'setting':10s} {'time s':>8s} " + " ".join(f"{c[:14]:>14s}" for c in cols + [extra]))
    for r in rows:
        if r["case"] != case:
            continue
        vals = " ".join(f"{r.get(c, np.nan):14.3e}" for c in cols + [extra])
        print(f"{r['scheme']:10s} {r['setting']:10s} {r['time']:8.3f} {vals}")


def ratios(rows):
    """Goal checks of issue 5: at equal time, event error vs the best staggered error
    within that time; event cost vs relaxed with 200 increments per branch."""
    out = []
    for case in ("single", "ensemble"):
        rs = [r for r in rows if r["case"] == case]
        st = [r for r in rs if r["scheme"] == "staggered" and np.isfinite(r["residual_eps22"])]
        ev = [r for r in rs if r["scheme"] == "event"]
        rel200 = [r for r in rs if r["scheme"] == "relaxed" and r["setting"] == "200 inc"]
        for e in ev:
            within = [s["residual_eps22"] for s in st if s["time"] <= e["time"]]
            best = min(within) if within else np.nan
            out.append(f"{case}: event {e['setting']}: {e['time']:.3g} s, error {e['residual_eps22']:.2e}; best staggered "
                       f"within that time {best:.2e} (ratio {best / max(e['residual_eps22'], 1e-16):.3g})"
                       + (f"; cost / relaxed-200 = {e['time'] / rel200[0]['time']:.2f}" if rel200 else ""))
    return out


def artefact_figure(path):
    """The paper's unloading artefact (§4.2 item 4, stage A): with one update per
    increment, an avalanche that starts near the peak is still running when the load
    turns, so the first unloading increments keep detaching and straining; with smaller
    increments it finishes before the load has moved, and the event scheme has none."""
    from matplotlib.figure import Figure
    from ncdtruss import run

    fig = Figure(figsize=(10, 4.4), dpi=120, layout="constrained")
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    ref = config("event", tol=REF_TOL)
    runs = [("event (reference)", ref, "k", 2.0)] + [
        (f"staggered, {n} increments", config("staggered", inc=n), f"C{i}", 1.0) for i, n in enumerate((25, 100, 400))]
    peaks = []
    for label, cfg, color, lw in runs:
        rec = run(cfg).records
        unl = np.flatnonzero(rec["branch"] == 1)
        pk = unl[0] - 1
        peaks.append((-rec["eps22"][pk], -rec["sigma22_norm"][pk]))
        for a in (a1, a2):
            a.plot(-rec["eps22"], -rec["sigma22_norm"], color=color, lw=lw, label=label)
        k = unl[: max(4, len(unl) // 10)]  # the first tenth of unloading
        a2.plot(-rec["eps22"][k], -rec["sigma22_norm"][k], "o", color=color, ms=3)
        det = rec["detachments"][k[-1]] - rec["detachments"][pk]
        a2.annotate(f"{det} detachments", (-rec["eps22"][k[-1]], -rec["sigma22_norm"][k[-1]]), color=color,
                    fontsize=7, textcoords="offset points", xytext=(4, -8))
    e0 = max(p[0] for p in peaks)
    s0 = max(p[1] for p in peaks)
    a2.set_xlim(e0 - 0.004, e0 + 0.0008)
    a2.set_ylim(0.75 * s0, 1.03 * s0)
    a1.set_title("whole cycle")
    a2.set_title("start of unloading (dots: first tenth of it)")
    for a in (a1, a2):
        a.set_xlabel(r"$-\varepsilon_{22}$")
        a.set_ylabel(r"$-\sigma_{22}/V_f E$")
        a.grid(alpha=0.3)
    a1.legend(fontsize=8)
    fig.suptitle("Staggered scheme: avalanches pending at the peak finish on the unloading branch")
    fig.savefig(path)


def plot(rows, path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2), dpi=120, layout="constrained")
    for k, case in enumerate(("single", "ensemble")):
        a = fig.add_subplot(1, 2, k + 1)
        for j, sch in enumerate(("staggered", "relaxed", "event")):
            rs = [r for r in rows if r["case"] == case and r["scheme"] == sch and np.isfinite(r["residual_eps22"])]
            if rs:
                a.loglog([r["time"] for r in rs], [max(r["residual_eps22"], 1e-16) for r in rs], "o-",
                         color=f"C{j}", label=sch)
        a.set_xlabel("wall time [s]" + (" (all specimens)" if case == "ensemble" else ""))
        a.set_ylabel("relative error of the residual eps22" + (" (mean)" if case == "ensemble" else ""))
        a.set_title("one lambda = 0.5 specimen" if case == "single" else "ensemble mean")
        a.grid(alpha=0.3, which="both")
        a.legend()
    fig.savefig(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--specimens", type=int, default=6, help="ensemble size (default 6)")
    ap.add_argument("-o", "--output", default="output/bench")
    a = ap.parse_args()
    from ncdtruss import init_petsc
    from ncdtruss.io.files import atomic_write, table_csv

    init_petsc([])
    os.makedirs(a.output, exist_ok=True)
    rows = []
    single(a.quick, rows)
    print_table(rows, "single")
    ensemble(a.quick, rows, 2 if a.quick else a.specimens)
    print_table(rows, "ensemble")
    print()
    for line in ratios(rows):
        print(line)
    keys = sorted({k for r in rows for k in r})
    atomic_write(os.path.join(a.output, "work_precision.csv"),
                 table_csv({k: [r.get(k, np.nan) for r in rows] for k in keys}, ["work-precision: relative errors "
                                                                               "against the event reference"]))
    plot(rows, os.path.join(a.output, "work_precision.png"))
    artefact_figure(os.path.join(a.output, "unloading_artefact.png"))
    print(f"\nwrote {a.output}/work_precision.csv, work_precision.png, unloading_artefact.png")


if __name__ == "__main__":
    main()
