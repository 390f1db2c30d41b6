#!/usr/bin/env python
"""The time series' bytes and write time per state (issue 13): the VTU as it was (inline
base64, uncompressed) against the compressed appended VTU, the XDMF + HDF5, the bytes a
collection file takes per added state, and zlib levels.

    python benchmarks/series_size.py                 # 10^2 .. 10^5 particles (~1 min)
    python benchmarks/series_size.py --big           # and 10^6 (~4 min, ~6 GB)
    python benchmarks/series_size.py --quick         # 10^2 and 10^4
    python benchmarks/series_size.py --csv output/bench/series_size

Each state is one frame of an n x n specimen (lambda 0.5, every field) strained by 0.2 %
and shaken by 1e-3 ax per coordinate, so that positions, forces and strains have the full
mantissas of a run's state; born drawn in 0..49, 1 % of the bonds flagged attached. Times
are medians of --repeats writes into the page cache (each file fsynced, as the series
does). The old VTU writer here is the one this change replaced, kept only as the baseline.
The fit under the first table is what ncdtruss.io.series.STATE_BYTES holds."""
import base64
import os
import shutil
import sys
import tempfile
from dataclasses import replace

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common as C  # noqa: E402
import numpy as np  # noqa: E402


def frame(n):
    from ncdtruss.config import SERIES_FIELDS
    from ncdtruss.io.series import network_frame

    cfg = C.config(n)
    sp, b = C.specimen(cfg)
    rng = np.random.default_rng(1)
    x = sp.positions * [1.002, 0.997] + rng.normal(0, 1e-3, sp.positions.shape)
    b.born[:] = rng.integers(0, 50, len(b))
    keys = b.keys(sp.n)[rng.random(len(b)) < 0.01]
    row = dict(state=1, load=-0.0123, sigma22=-0.0123, sigma22_norm=-0.011, eps11=1.9e-3, eps22=-3.1e-3,
               L=sp.period0 * 1.002, H=float(n))
    t0 = C.perf()
    fr = network_frame(x, sp.period0 * 1.002, b, sp.positions, sp.bottom, sp.top, 1.0, SERIES_FIELDS, keys, row)
    return fr, len(b), C.perf() - t0


def old_vtu_text(fr):
    """The VTU the series wrote before issue 13: inline base64 DataArrays, uncompressed."""
    types = {np.dtype(np.float64): "Float64", np.dtype(np.int32): "Int32", np.dtype(np.int64): "Int64",
             np.dtype(np.uint8): "UInt8"}

    def arr(name, a, ncomp=None):
        a = np.ascontiguousarray(a)
        ncomp = ncomp or (a.shape[1] if a.ndim == 2 else 1)
        raw = a.tobytes()
        blob = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
        return (f'<DataArray type="{types[a.dtype]}" Name="{name}" NumberOfComponents="{ncomp}" '
                f'format="binary">{blob}</DataArray>')

    c = fr.cells
    out = ['<?xml version="1.0"?>', '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
           'header_type="UInt64">', "<UnstructuredGrid>", "<FieldData>"]
    out += [f'<DataArray type="{"Int64" if isinstance(v, int) else "Float64"}" Name="{k}" NumberOfTuples="1" '
            f'format="ascii">{v!r}</DataArray>' for k, v in fr.field_data.items()]
    out += ["</FieldData>", f'<Piece NumberOfPoints="{len(fr.points)}" NumberOfCells="{len(c)}">',
            "<Points>" + arr("Points", fr.points) + "</Points>", "<Cells>", arr("connectivity", c.reshape(-1)),
            arr("offsets", 2 * np.arange(1, len(c) + 1, dtype=np.int64)), arr("types", np.full(len(c), 3, np.uint8)),
            "</Cells>", "<PointData>", *[arr(k, v) for k, v in fr.point_data.items()], "</PointData>",
            "<CellData>", *[arr(k, v) for k, v in fr.cell_data.items()], "</CellData>",
            "</Piece></UnstructuredGrid></VTKFile>\n"]
    return "\n".join(out)


def measure(fr, reps, tmp):
    """{what: (bytes per state, median s per state)} of the old VTU, the new VTU, the XDMF."""
    from ncdtruss.io.files import atomic_write
    from ncdtruss.io.series import XdmfSeries, xdmf_grid
    from ncdtruss.io.vtkxml import write_vtu

    old, new = os.path.join(tmp, "old.vtu"), os.path.join(tmp, "new.vtu")
    t_old, t_new = [], []
    for _ in range(reps):           # taking turns: a change in the machine's load hits both
        t, _ = C.timed(lambda: atomic_write(old, old_vtu_text(fr)), 1)
        t_old.append(t)
        t, size = C.timed(lambda: write_vtu(new, fr.points, fr.cells, fr.point_data, fr.cell_data,
                                            fr.field_data), 1)
        t_new.append(t)
    t_old, t_new = C.median(t_old), C.median(t_new)
    xd = os.path.join(tmp, "xdmf")
    shutil.rmtree(xd, ignore_errors=True)
    os.makedirs(xd)
    sink, ts = XdmfSeries(xd), []
    for k in range(reps):
        t0 = C.perf()
        sink.add(frame_state(fr, k))
        ts.append(C.perf() - t0)
    h5 = os.path.getsize(os.path.join(xd, "network.h5")) / reps
    text = len(xdmf_grid(fr, "state_000001")) + 1
    out = {"vtu old": (os.path.getsize(old), t_old), "vtu new": (size, t_new), "xdmf": (h5 + text, C.median(ts))}
    shutil.rmtree(xd)
    return out, text


def frame_state(fr, k):
    return replace(fr, state=k, time=float(k), field_data={**fr.field_data, "state": k})


def levels(fr, reps):
    """(label, bytes, median s) of compressing every array of the frame at zlib levels."""
    from ncdtruss.io.vtkxml import compressed, grid_arrays

    arrays = list(grid_arrays(fr.points, fr.cells)) + list(fr.point_data.values()) + list(fr.cell_data.values())
    out = []
    for label, level, store in (("1, noise stored (the default)", 1, 0.9), ("1", 1, 1.0), ("2", 2, 1.0),
                                ("3", 3, 1.0), ("6 (zlib's default)", 6, 1.0), ("0 (stored)", 0, 1.0)):
        t, z = C.timed(lambda: [c for a in arrays for c in compressed(a, level, store_above=store)], reps)
        out.append((label, sum(len(c) for c in z), t))
    return out


def main():
    ap = C.parser(__doc__, "10 and 100 only, 2 repeats")
    ap.add_argument("--big", action="store_true", help="also 1000 x 1000 (10^6 particles)")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    sizes, reps = ([10, 100], 2) if a.quick else ([10, 32, 100, 316] + [1000] * a.big, a.repeats)
    tmp = tempfile.mkdtemp(prefix="ncd_series_size_")
    t = C.Table("series_size", f"One written state: bytes and write time (median of {reps})",
                ["particles", "bonds", "VTU old MB", "VTU new MB", "old/new", "VTU old ms", "VTU new ms",
                 "XDMF MB", "XDMF ms", "frame ms", "new B/bond"])
    rows, texts, big = [], [], None
    try:
        for n in sizes:
            C.progress("series_size", f"{n} x {n}")
            fr, nb, t_frame = frame(n)
            with C.Load():
                m, text = measure(fr, reps, tmp)
            (bo, to), (bn, tn), (bx, tx) = m["vtu old"], m["vtu new"], m["xdmf"]
            t.add(C.fmt_n(n * n), [nb, bo / 1e6, bn / 1e6, bo / bn, to, tn, bx / 1e6, tx, t_frame, bn / nb],
                  ["d", ".3f", ".3f", ".2f", C.fmt_ms, C.fmt_ms, ".3f", C.fmt_ms, C.fmt_ms, ".1f"])
            rows.append((nb, bn, bx))
            texts.append(text)
            if n == 316 or big is None:
                big = fr
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    nb, bn, bx = (np.array(v, float) for v in zip(*rows))
    fit = {k: np.polyfit(nb, v, 1, w=1 / v) for k, v in (("vtu", bn), ("xdmf", bx))}   # relative errors
    t.notes.append("fit bytes = a + b x bonds (least relative squares): " + ", ".join(
        f"{k} a = {f[1]:.0f}, b = {f[0]:.1f}" for k, f in fit.items()))
    c = C.Table("collections", "Bytes written to the collection file when state S is added",
                ["file", "S = 10", "S = 1000", "S = 10^5"])
    pvd = len('<DataSet timestep="1000.0" group="" part="0" file="vtu/network_001000.vtu"/>\n')
    tail = {"network.pvd": len("</Collection>\n</VTKFile>\n"), "network.xdmf": len("</Grid>\n</Domain>\n</Xdmf>\n")}
    for name, entry in (("network.pvd", pvd), ("network.xdmf", texts[-1])):
        c.add(f"{name}, old (rewritten whole)", [s * entry for s in (10, 1000, 10**5)], "d")
        c.add(f"{name}, new (entry + closing tags)", [entry + tail[name]] * 3, "d")
    lv = C.Table("levels", f"zlib level, {C.fmt_n(len(big.points))} points: every array of a state compressed "
                 f"(median of {reps})", ["level", "MB", "ms"])
    for label, size, sec in levels(big, reps):
        lv.add(label, [size / 1e6, sec], [".3f", C.fmt_ms])
    t.notes.append(C.load_note())
    C.write_tables([t, c, lv], a.csv)


if __name__ == "__main__":
    main()
