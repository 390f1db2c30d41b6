#!/usr/bin/env python
"""Run time against error for every scheme (docs/accuracy.md; ``make bench-accuracy``).

``run(cfg)`` of the default specimen and of an ensemble (seeds 0..N-1), staggered and
relaxed at 25 ... 1600 increments per branch, event at load tolerances 1e-2 ... 1e-9,
against the event reference at 1e-12: relative errors of the residual strains, W_p, the
detachments and attachments, and the eps22 curve's RMS distance (single) or the median
single-specimen error (ensemble: errors of the means). Times: medians over 'reps'; an
ensemble's is the sum over its specimens. Ratios against the same run's baselines (best
staggered error within the event time; event time / relaxed at 200). Writes
DIR/work_precision.csv (or --csv), DIR/work_precision.png, DIR/unloading_artefact.png.

    python benchmarks/work_precision.py -o output/bench      # ~4 min
    python benchmarks/work_precision.py --quick              # fewer settings, 2 specimens
"""
import os

import numpy as np
from common import Load, Table, config, load_note, median, parser, perf, petsc, timed, write_csv

INCS, TOLS, REF_TOL = [25, 50, 100, 200, 400, 800, 1600], [1e-2, 1e-3, 1e-5, 1e-7, 1e-9], 1e-12
KEYS = ("residual_eps22", "residual_eps11", "plastic_energy", "detachments", "attachments")


def cfg_of(scheme, seed=0, inc=100, tol=1e-9):
    return config(10, f"scheme.name={scheme}", f"specimen.seed={seed}", f"load.increments={inc}",
                  *([f"scheme.load_tol={tol}"] if scheme == "event" else []))


def variants(quick):
    for sch in ("staggered", "relaxed"):
        for n in [25, 200] if quick else INCS:
            yield sch, f"{n} inc", dict(inc=n), 3 if n <= 200 else 1
    for t in [1e-3, 1e-7] if quick else TOLS:
        yield "event", f"tol {t:g}", dict(tol=t), 3


def curve(rec, targets, grid):
    """eps22 at the path coordinates ``grid`` (branch + fraction of it): linear between
    states, a step at an avalanche (several states at one load)."""
    a, z = np.asarray(targets[:-1])[rec["branch"]], np.asarray(targets[1:])[rec["branch"]]
    s = rec["branch"] + (rec["load"] - a) / (z - a)
    last, first = np.r_[s[1:] != s[:-1], True], np.r_[True, s[1:] != s[:-1]]
    xs = np.concatenate([s[last], s[first & ~last] - 1e-12])
    ys = np.concatenate([rec["eps22"][last], rec["eps22"][first & ~last]])
    order = np.argsort(xs, kind="stable")
    return np.interp(grid, xs[order], ys[order])


def errors(s, q):
    return {k: abs(s[k] / q[k] - 1.0) if s.get(k) is not None and q[k] else np.nan for k in KEYS}


def single(quick, rows):
    from ncdtruss import run

    ref = run(cfg_of("event", tol=REF_TOL)).summary
    dense = cfg_of("event", inc=1600, tol=REF_TOL)  # output points only: the same events
    targets, grid = dense.load.resolved_targets(), np.linspace(0, 2, 1601)
    ref_curve = curve(run(dense).records, targets, grid)
    print(f"single specimen (lambda 0.5, seed 0), reference event tol {REF_TOL:g}: residual eps22 "
          f"{ref['residual_eps22']:.10g}, W_p {ref['plastic_energy']:.10g}, {ref['detachments']} detachments")
    for sch, label, kw, reps in variants(quick):
        t, r = timed(lambda: run(cfg_of(sch, **kw)), reps)
        c = curve(r.records, targets, grid)
        rows.append(dict(case="single", scheme=sch, setting=label, time=t, reps=reps, **errors(r.summary, ref),
                         extra=float(np.sqrt(np.mean((c - ref_curve) ** 2)) / np.abs(ref_curve).max())))


def ensemble(quick, rows, n):
    from ncdtruss import run

    refs = [run(cfg_of("event", seed=k, tol=REF_TOL)).summary for k in range(n)]
    ref_mean = {k: float(np.mean([s[k] for s in refs])) for k in KEYS}
    print(f"ensemble of {n} specimens: reference mean residual eps22 {ref_mean['residual_eps22']:.8g}")
    for sch, label, kw, _ in variants(quick):
        res = [timed(lambda: run(cfg_of(sch, seed=k, **kw)), 1) for k in range(n)]
        ss, t = [r.summary for _, r in res], sum(t for t, _ in res)
        row = dict(case="ensemble", scheme=sch, setting=label, time=t, reps=1)
        if all(s["outcome"] == "completed" for s in ss):
            row.update(errors({k: float(np.mean([s[k] for s in ss])) for k in KEYS}, ref_mean),
                       extra=median(abs(s["residual_eps22"] / q["residual_eps22"] - 1) for s, q in zip(ss, refs)))
        rows.append(row)


def ratios(rows):
    """The event scheme against the same run's baselines: the best staggered error within
    its time, and its time over relaxed at 200 increments per branch."""
    for case in ("single", "ensemble"):
        rs = [r for r in rows if r["case"] == case]
        st = [r for r in rs if r["scheme"] == "staggered" and np.isfinite(r.get("residual_eps22", np.nan))]
        rel = [r["time"] for r in rs if r["scheme"] == "relaxed" and r["setting"] == "200 inc"]
        for e in (r for r in rs if r["scheme"] == "event"):
            best = min([s["residual_eps22"] for s in st if s["time"] <= e["time"]], default=np.nan)
            err = e.get("residual_eps22", np.nan)
            within = f"{best:.2e} (ratio {best / max(err, 1e-16):.3g})" if best == best else "none (all slower)"
            print(f"{case}: event {e['setting']}: {e['time']:.3g} s, error {err:.2e}; best staggered within that "
                  f"time {within}"
                  + (f"; cost / relaxed-200 = {e['time'] / rel[0]:.2f}" if rel else ""))


def artefact_figure(path):
    """One update per increment: an avalanche that starts near the peak is still running when
    the load turns, and the first unloading increments keep detaching (paper 4.2, item 4)."""
    from matplotlib.figure import Figure
    from ncdtruss import run

    fig = Figure(figsize=(10, 4.4), dpi=120, layout="constrained")
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    peaks = []
    for i, (label, cfg) in enumerate([("event (reference)", cfg_of("event", tol=REF_TOL))] + [
            (f"staggered, {n} increments", cfg_of("staggered", inc=n)) for n in (25, 100, 400)]):
        rec, color = run(cfg).records, "k" if i == 0 else f"C{i - 1}"
        unl = np.flatnonzero(rec["branch"] == 1)
        e, s, pk, k = -rec["eps22"], -rec["sigma22_norm"], unl[0] - 1, unl[: max(4, len(unl) // 10)]
        peaks.append((e[pk], s[pk]))
        for a in (a1, a2):
            a.plot(e, s, color=color, lw=2.0 if i == 0 else 1.0, label=label)
        a2.plot(e[k], s[k], "o", color=color, ms=3)
        a2.annotate(f"{rec['detachments'][k[-1]] - rec['detachments'][pk]} detachments", (e[k[-1]], s[k[-1]]),
                    color=color, fontsize=7, textcoords="offset points", xytext=(4, -8))
    e0, s0 = np.max(peaks, axis=0)
    a2.set(xlim=(e0 - 0.004, e0 + 0.0008), ylim=(0.75 * s0, 1.03 * s0), title="start of unloading (dots: first "
           "tenth of it)")
    a1.set_title("whole cycle")
    for a in (a1, a2):
        a.set(xlabel=r"$-\varepsilon_{22}$", ylabel=r"$-\sigma_{22}/V_f E$")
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
            rs = [r for r in rows if r["case"] == case and r["scheme"] == sch and np.isfinite(r.get(KEYS[0], np.nan))]
            a.loglog([r["time"] for r in rs], [max(r[KEYS[0]], 1e-16) for r in rs], "o-", color=f"C{j}", label=sch)
        ens = case == "ensemble"
        a.set(xlabel="wall time [s]" + " (all specimens)" * ens, title="ensemble mean" if ens else
              "one lambda = 0.5 specimen", ylabel="relative error of the residual eps22" + " (mean)" * ens)
        a.grid(alpha=0.3, which="both")
        a.legend()
    fig.savefig(path)


def main(argv=None):
    ap = parser(__doc__, "staggered/relaxed at 25 and 200 increments, event at 1e-3 and 1e-7, 2 specimens",
                "the CSV of both tables (default DIR/work_precision.csv)")
    ap.add_argument("--specimens", type=int, default=6, help="ensemble size (default 6; 2 with --quick)")
    ap.add_argument("-o", "--output", default="output/bench", help="directory of the figures (default output/bench)")
    a = ap.parse_args(argv)
    petsc()
    t0, rows, n = perf(), [], 2 if a.quick else a.specimens
    with Load():
        single(a.quick, rows)
        ensemble(a.quick, rows, n)
    for case, extra, title in (("single", "curve (RMS / max)", "One lambda = 0.5 specimen (10 x 10, seed 0)"),
                               ("ensemble", "median single eps22_res", f"Means of the ensemble (seeds 0-{n - 1})")):
        t = Table(case, f"{title}: relative errors against the event reference (tolerance {REF_TOL:g}), time = "
                  "median over 'reps'", ["scheme", "setting", "time [s]", "reps", "eps22_res", "eps11_res", "W_p",
                                         "detachments", "attachments", extra])
        for r in (r for r in rows if r["case"] == case):
            t.add(r["scheme"], [r["setting"], r["time"], r["reps"]] + [r.get(k, np.nan) for k in KEYS + ("extra",)],
                  [str, ".3g", str] + [".2e"] * 6)
        print("\n" + t.markdown())
    print()
    ratios(rows)
    os.makedirs(a.output, exist_ok=True)
    path = write_csv(a.csv or os.path.join(a.output, "work_precision.csv"), rows, [
        "work-precision: relative errors against the event reference; extra: curve RMS (single), median single error"])
    plot(rows, os.path.join(a.output, "work_precision.png"))
    artefact_figure(os.path.join(a.output, "unloading_artefact.png"))
    print(f"\nwrote {path}, {a.output}/work_precision.png, unloading_artefact.png\n{load_note()}\n"
          f"total wall time {perf() - t0:.0f} s")


if __name__ == "__main__":
    main()
