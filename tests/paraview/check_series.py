"""Open an ncdtruss time series in ParaView and check it, reader by reader and state by state.

Run with Debian's ParaView (``make test-paraview`` does all of this)::

    ncdtruss run --write vtu,xdmf --set load.increments=20 -o output/paraview
    xvfb-run -a pvpython tests/paraview/check_series.py output/paraview

``pvpython`` is the system Python with ParaView's modules, so this script imports
neither ncdtruss nor the venv's numpy: it reads ``records.csv`` and ``summary.json``
with the standard library and looks at the data through VTK objects. It runs in
pvpython's built-in mode (no ``Connect()``), where a proxy's client-side object holds
the data. Rendering needs a display: on Debian's build ``--force-offscreen-rendering``
segfaults and ``pvbatch`` aborts without an X server, hence ``xvfb-run -a``.

What is checked (docs/visualization.md describes the layout and every step used here):

* every reader -- PVDReader (network.pvd), XDMFReader, Xdmf3ReaderS, Xdmf3ReaderT
  (network.xdmf), OpenDataFile on both files -- lists the run's states as its time
  values, and at every one of them: cells = bonds + seam bonds (seam bonds, the cells
  with ``bond_shift`` != 0, are drawn twice), the distinct (bond_i, bond_j, bond_shift)
  are the state's bonds, points = particles + 2 x seam bonds (>= particles), every cell
  has two points, the arrays are there, and the field data (state, load, sigma22, ...)
  is the state's row of records.csv;
* the steps of docs/visualization.md, at every state: *Threshold* on ``attached`` (the
  bonds the update before the state attached, as counted in records.csv), *Threshold*
  on ``ghost`` with *All Scalars* (the bonds between real particles), *Clip* by x = 0
  and x = L, *Warp By Vector* on ``displacement`` (scale -1 gives back positions.csv),
  *Glyph* of ``net_force``, *Annotate Global Data*; the spreadsheet's *Field Data* at three
  states; *Annotate Time* at the screenshot's;
* colouring: *Rescale to Data Range Over All Timesteps* gives the range of axial_force
  over the states; the symmetric range (-a, a) is set and stays through *Play*;
* bonds as lines and particles as points: a second ``Show()`` of the same source gives
  back the same representation, a *Pass Arrays* filter gives a second one;
* a screenshot (PNG) of one state during yield.

With ``--pieces`` the series is an MPI run's on strips (``mpiexec -n P ncdtruss run
--write vtu,xdmf``): every state in pieces, one per process. The readers' checks count
each point once, where its piece owns it (``vtkGhostType`` 0, by ``global_point_id``);
the filters run on the XDMF (Xdmf3ReaderT), as a *Threshold* on the ``.pvtu`` pieces
crashes ParaView 5.11 (docs/visualization.md).

Prints a table of the checks and exits 1 on any failure, naming reader, state and check.
"""
import argparse
import csv
import json
import os
import sys
import time
import xml.etree.ElementTree as ET

from paraview.simple import (AnnotateGlobalData, AnnotateTime, Clip, ColorBy, CreateView, Delete, ExportView,
                             GetActiveViewOrCreate, GetAnimationScene, GetColorTransferFunction,
                             GetOpacityTransferFunction, GetScalarBar, Glyph, OpenDataFile, PassArrays, PVDReader,
                             Render, SaveScreenshot, Show, Threshold, WarpByVector, XDMFReader, Xdmf3ReaderS,
                             Xdmf3ReaderT)

POINT_ARRAYS = ("ghost", "displacement", "particle_id", "boundary", "net_force")
CELL_ARRAYS = ("bond_i", "bond_j", "bond_shift", "axial_force", "strain", "d0", "born", "attached")
FIELD_DATA = ("state", "load", "sigma22", "sigma22_norm", "eps11", "eps22", "L", "H")


class Report:
    """Rows of the table (check, where, how many states or items, result) and the failures."""

    def __init__(self):
        self.rows = []
        self.failures = []

    def fail(self, where, state, check, msg):
        at = f" state {state}" if state is not None else ""
        self.failures.append(f"FAIL {where}{at}: {check}: {msg}")

    def row(self, check, where, count, nfail_before):
        """A row for the checks since len(failures) was nfail_before."""
        self.row_n(check, where, count, len(self.failures) - nfail_before)

    def row_n(self, check, where, count, nfail):
        self.rows.append((check, where, count, "ok" if nfail == 0 else f"FAIL ({nfail})"))

    def print(self):
        w = [max(len(str(r[k])) for r in self.rows + [("check", "reader/filter", "states", "result")])
             for k in range(4)]
        line = "  ".join(f"{{:<{x}}}" for x in w)
        print(line.format("check", "reader/filter", "states", "result"))
        print(line.format(*("-" * x for x in w)))
        for r in self.rows:
            print(line.format(*r))


def read_records(run_dir):
    with open(os.path.join(run_dir, "records.csv"), newline="") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    return {int(r["state"]): r for r in rows}


def particles(run_dir):
    try:
        with open(os.path.join(run_dir, "summary.json")) as f:
            return int(json.load(f)["particles"])
    except (OSError, KeyError, ValueError):
        with open(os.path.join(run_dir, "positions.csv")) as f:
            return sum(1 for line in f if line.strip()) - 1


def positions(run_dir):
    with open(os.path.join(run_dir, "positions.csv"), newline="") as f:
        return [(float(r["x"]), float(r["y"])) for r in csv.DictReader(f)]


def close(a, b, rel):
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


# --pieces: a series an MPI run on strips wrote (each state in pieces, one per process;
# a point another piece owns is a copy with vtkGhostType = 1)
PIECES = False


def output(proxy, t):
    """The proxy's data at time t: the single vtkUnstructuredGrid / vtkTable / ... (a
    composite output must hold exactly one leaf; with --pieces its leaves, the pieces,
    appended into one grid)."""
    proxy.UpdatePipeline(t)
    obj = proxy.GetClientSideObject().GetOutputDataObject(0)
    if obj.IsA("vtkCompositeDataSet"):
        leaves = []
        it = obj.NewIterator()
        it.InitTraversal()
        while not it.IsDoneWithTraversal():
            leaves.append(it.GetCurrentDataObject())
            it.GoToNextItem()
        full = [x for x in leaves if x.GetNumberOfPoints()]   # (an empty piece, e.g. of a Threshold, may lack arrays)
        if PIECES and len(full) <= 1:
            return (full or leaves)[0]
        if PIECES and len(leaves) > 1:
            from vtkmodules.vtkFiltersCore import vtkAppendFilter

            app = vtkAppendFilter()
            for leaf in full or leaves[:1]:
                app.AddInputData(leaf)
            app.Update()
            grid = app.GetOutput()
            grid.GetFieldData().ShallowCopy(leaves[0].GetFieldData())
            return grid
        if len(leaves) != 1:
            raise RuntimeError(f"composite output with {len(leaves)} blocks, expected 1")
        obj = leaves[0]
    return obj


def values(data, name, comp=0):
    a = data.GetArray(name)
    if a is None:
        return None
    return [a.GetComponent(k, comp) for k in range(a.GetNumberOfTuples())]


def field(grid, name):
    a = grid.GetFieldData().GetArray(name)
    return None if a is None else a.GetTuple1(0)


# -- 1. the readers ------------------------------------------------------------------------------

def readers(run_dir):
    pvd = os.path.join(run_dir, "network.pvd")
    xdmf = os.path.join(run_dir, "network.xdmf")
    return [("PVDReader", lambda: PVDReader(FileName=pvd)),
            ("XDMFReader", lambda: XDMFReader(FileNames=[xdmf])),
            ("Xdmf3ReaderS", lambda: Xdmf3ReaderS(FileName=[xdmf])),
            ("Xdmf3ReaderT", lambda: Xdmf3ReaderT(FileName=[xdmf])),
            ("OpenDataFile(.pvd)", lambda: OpenDataFile(pvd)),
            ("OpenDataFile(.xdmf)", lambda: OpenDataFile(xdmf))]


def check_state(rep, name, grid, t, rec, n):
    """Structure and field data of one state; returns the state's seam-bond count m."""
    s = int(round(t))
    pd, cd = grid.GetPointData(), grid.GetCellData()
    missing = [a for a in POINT_ARRAYS if pd.GetArray(a) is None] + \
              [a for a in CELL_ARRAYS if cd.GetArray(a) is None] + \
              [a for a in FIELD_DATA if grid.GetFieldData().GetArray(a) is None]
    if missing:
        rep.fail(name, s, "arrays", f"missing {missing}")
        return None
    bi, bj, bs = values(cd, "bond_i"), values(cd, "bond_j"), values(cd, "bond_shift")
    nseam_cells = sum(1 for v in bs if v != 0)
    m = nseam_cells // 2
    bonds = int(rec["bonds"])
    nc, np_ = grid.GetNumberOfCells(), grid.GetNumberOfPoints()
    if nseam_cells % 2:
        rep.fail(name, s, "seam", f"{nseam_cells} cells with bond_shift != 0 (odd: each seam bond has two)")
    if nc != bonds + m:
        rep.fail(name, s, "cells = bonds + seam bonds", f"{nc} cells != {bonds} bonds (records.csv) + {m} seam bonds")
    distinct = len(set(zip(bi, bj, bs)))
    if distinct != bonds:
        rep.fail(name, s, "distinct (bond_i, bond_j, bond_shift)", f"{distinct} != {bonds} bonds")
    ghost = values(pd, "ghost")
    if PIECES:
        # each point once where its piece owns it; particles (global id < n) have ghost 0
        dup, gid = values(pd, "vtkGhostType"), values(pd, "global_point_id")
        if dup is None or gid is None:
            rep.fail(name, s, "pieces", "no vtkGhostType / global_point_id: not a series in pieces")
            return None
        own = [k for k in range(np_) if dup[k] == 0]
        if sorted(int(gid[k]) for k in own) != list(range(n + 2 * m)):
            rep.fail(name, s, "points", f"{len(own)} owned points, expected {n} particles + 2 x {m} ghosts once each")
        if any((int(gid[k]) < n) != (ghost[k] == 0) for k in own):
            rep.fail(name, s, "ghost", "points with global id < n must have ghost = 0, the others +-1")
    else:
        if np_ < n or np_ != n + 2 * m:
            rep.fail(name, s, "points", f"{np_} points, expected {n} particles + 2 x {m} ghosts")
        if any(g != 0 for g in ghost[:n]) or any(g == 0 for g in ghost[n:]):
            rep.fail(name, s, "ghost", "the first n points must have ghost = 0, the others +-1")
    two = sum(1 for k in range(nc) if grid.GetCell(k).GetNumberOfPoints() != 2)
    if two:
        rep.fail(name, s, "cells are segments", f"{two} cells without exactly 2 points")
    st = field(grid, "state")
    if st is None or int(round(st)) != s or abs(t - s) > 1e-12:
        rep.fail(name, s, "field data state = time", f"state {st} at time {t}")
    for k in FIELD_DATA[1:]:
        v = field(grid, k)
        if v is None or not close(v, float(rec[k]), 1e-12):
            rep.fail(name, s, f"field data {k}", f"{v} != records.csv {rec[k]}")
    return m


def check_readers(rep, run_dir, records, n):
    expect = sorted(records)
    root = ET.parse(os.path.join(run_dir, "network.pvd")).getroot()
    pvd_states = [float(ds.get("timestep")) for ds in root.iter("DataSet")]
    f0 = len(rep.failures)
    if [int(round(t)) for t in pvd_states] != expect:
        rep.fail("network.pvd", None, "states", f"{len(pvd_states)} DataSets, records.csv has {len(expect)} states")
    rep.row("network.pvd lists every state of records.csv", "network.pvd", len(pvd_states), f0)
    seams = {}
    for name, make in readers(run_dir):
        f0 = len(rep.failures)
        t0 = time.time()
        try:
            r = make()
            ts = list(r.TimestepValues)
        except Exception as e:          # noqa: BLE001 - report any reader failure
            rep.fail(name, None, "open", repr(e))
            rep.row("opens the series", name, 0, f0)
            continue
        if [int(round(t)) for t in ts] != expect or any(abs(t - round(t)) > 1e-12 for t in ts):
            rep.fail(name, None, "time values", f"{len(ts)} time values {ts[:3]}..., expected the states "
                                                f"{expect[0]}..{expect[-1]} ({len(expect)})")
        for t in ts:
            s = int(round(t))
            if s not in records:
                continue
            try:
                m = check_state(rep, name, output(r, t), t, records[s], n)
            except Exception as e:      # noqa: BLE001
                rep.fail(name, s, "read", repr(e))
                continue
            if name == "PVDReader":
                seams[s] = m
        rep.row(f"opens, steps, cells/points/field data ({time.time() - t0:.1f} s)",
                f"{name} [{r.GetXMLName()}]", len(ts), f0)
        Delete(r)
    return seams


# -- 2. the filters of docs/visualization.md -------------------------------------------------------

def check_filters(rep, run_dir, records, n, seams):
    if PIECES:   # (a Threshold on the .pvtu pieces crashes ParaView 5.11: docs/visualization.md)
        r = Xdmf3ReaderT(FileName=[os.path.join(run_dir, "network.xdmf")])
    else:
        r = PVDReader(FileName=os.path.join(run_dir, "network.pvd"))
    ts = list(r.TimestepValues)
    x0 = positions(run_dir)

    att = Threshold(Input=r, Scalars=["CELLS", "attached"], LowerThreshold=1, UpperThreshold=1,
                    ThresholdMethod="Between")
    real = Threshold(Input=r, Scalars=["POINTS", "ghost"], LowerThreshold=0, UpperThreshold=0,
                     ThresholdMethod="Between", AllScalars=1)
    left = Clip(Input=r, ClipType="Plane", Invert=0)       # keeps x >= 0
    left.ClipType.Origin = [0, 0, 0]
    left.ClipType.Normal = [1, 0, 0]
    strip = Clip(Input=left, ClipType="Plane", Invert=1)   # keeps x <= L
    strip.ClipType.Normal = [1, 0, 0]
    warp = WarpByVector(Input=r, Vectors=["POINTS", "displacement"], ScaleFactor=-1.0)
    glyph = Glyph(Input=r, GlyphType="Arrow", OrientationArray=["POINTS", "net_force"],
                  ScaleArray=["POINTS", "net_force"], ScaleFactor=20.0, GlyphMode="All Points")
    note = AnnotateGlobalData(Input=r, SelectArrays="load", Prefix="load = ")

    fails = dict.fromkeys(("att", "real", "clip", "warp", "glyph", "note"), 0)
    states = sorted(records)
    for t in ts:
        s = int(round(t))
        if s not in records or s not in seams or seams[s] is None:
            continue
        rec = records[s]
        k = states.index(s)
        before = len(rep.failures)
        j = ts.index(t)
        if j > 0 and int(round(ts[j - 1])) in records:
            # attached: since the previous *written* state; with every state written, the
            # attachments of records.csv by the update before this state, else at most those
            prev = int(round(ts[j - 1]))
            born = int(rec["attachments"]) - int(records[prev]["attachments"])
            g = output(att, t)
            cd = g.GetCellData()
            got = len(set(zip(values(cd, "bond_i"), values(cd, "bond_j"), values(cd, "bond_shift")))) \
                if g.GetNumberOfCells() else 0
            if got > born or (got != born and prev == states[k - 1]):
                rep.fail("Threshold attached 1..1", s, "attached bonds",
                         f"{got} distinct bonds, records.csv counts {born} attachments since state {prev}")
        fails["att"] += len(rep.failures) - before
        before = len(rep.failures)
        g = output(real, t)
        want = int(rec["bonds"]) - seams[s]
        if g.GetNumberOfCells() != want or any(v != 0 for v in values(g.GetCellData(), "bond_shift")):
            rep.fail("Threshold ghost 0..0 All Scalars", s, "real bonds",
                     f"{g.GetNumberOfCells()} cells, expected {want} bonds without seam ones")
        fails["real"] += len(rep.failures) - before
        before = len(rep.failures)
        L = float(rec["L"])
        strip.ClipType.Origin = [L, 0, 0]
        g = output(strip, t)
        b = g.GetBounds()
        # (a Clip of the XDMF readers' output cuts within ~3e-8 of the plane, serial series
        # too: checked by hand; the .pvd's within 1e-9)
        tol = 1e-7 if PIECES else 1e-9
        if (g.GetNumberOfCells() < want or b[0] < -tol or b[1] > L + tol
                or g.GetCellData().GetArray("axial_force") is None):
            rep.fail("Clip x = 0, x = L", s, "strip", f"{g.GetNumberOfCells()} cells, x in [{b[0]}, {b[1]}], L = {L}")
        fails["clip"] += len(rep.failures) - before
        before = len(rep.failures)
        g = output(warp, t)
        at = range(n)
        if PIECES:     # each particle where its piece owns it
            dup, gid = values(g.GetPointData(), "vtkGhostType"), values(g.GetPointData(), "global_point_id")
            at = {int(gid[k]): k for k in range(g.GetNumberOfPoints()) if dup[k] == 0 and gid[k] < n}
        err = max(max(abs(g.GetPoint(at[i])[0] - x0[i][0]), abs(g.GetPoint(at[i])[1] - x0[i][1])) for i in range(n))
        if err > 1e-9:
            rep.fail("Warp By Vector displacement x -1", s, "x - u = x0", f"max |x - u - x0| = {err:.3g}")
        fails["warp"] += len(rep.failures) - before
        before = len(rep.failures)
        g = output(glyph, t)
        if g.GetNumberOfPoints() == 0 or g.GetNumberOfCells() == 0:
            rep.fail("Glyph net_force", s, "arrows", "empty output")
        fails["glyph"] += len(rep.failures) - before
        before = len(rep.failures)
        g = output(note, t)
        text = g.GetValue(0, 0).ToString() if g.GetNumberOfRows() else ""
        try:
            ok = text.startswith("load =") and close(float(text.split("=")[1]), float(rec["load"]), 1e-5)
        except ValueError:
            ok = False
        if not ok:
            rep.fail("Annotate Global Data load", s, "text", f"{text!r}, records.csv load = {rec['load']}")
        fails["note"] += len(rep.failures) - before
    nst = len(seams)
    rep.row_n("Threshold attached 1..1 = attachments (records)", "Threshold", nst, fails["att"])
    rep.row_n("Threshold ghost 0..0, All Scalars = bonds - seam", "Threshold", nst, fails["real"])
    rep.row_n("Clip x=0 (Invert off), x=L (Invert on) in [0, L]", "Clip x 2", nst, fails["clip"])
    rep.row_n("Warp By Vector displacement, -1: x0 of positions.csv", "WarpByVector", nst, fails["warp"])
    rep.row_n("Glyph Arrow, net_force", "Glyph", nst, fails["glyph"])
    rep.row_n("Annotate Global Data 'load' = records.csv", "AnnotateGlobalData", nst, fails["note"])

    # Spreadsheet View, Attribute: Field Data (exported as CSV)
    f0 = len(rep.failures)
    sv = CreateView("SpreadSheetView")
    Show(r, sv)
    sv.FieldAssociation = "Field Data"
    probe = [states[0], states[len(states) // 2], states[-1]]
    for s in probe:
        sv.ViewTime = float(s)
        path = os.path.join(run_dir, "paraview_field_data.csv")
        ExportView(path, view=sv)
        with open(path, newline="") as f:
            row = next(csv.DictReader(f))
        for key in FIELD_DATA:
            if key not in row or not close(float(row[key]), float(records[s][key]), 1e-5):
                rep.fail("SpreadSheetView Field Data", s, key, f"{row.get(key)} != records.csv {records[s][key]}")
        os.unlink(path)
    rep.row("Spreadsheet View, Attribute: Field Data", "SpreadSheetView", len(probe), f0)
    Delete(sv)
    return r, note


# -- 3. colouring, points + lines, play, screenshot -------------------------------------------------

def color_symmetric(disp, name):
    """docs/visualization.md step 2, as printed there: colour by the cell field ``name`` on
    its range over all timesteps made symmetric about zero, and keep that range."""
    ColorBy(disp, ("CELLS", name))
    lut = GetColorTransferFunction(name)
    lut.ApplyPreset("Cool to Warm", True)
    disp.RescaleTransferFunctionToDataRangeOverTime()
    lo, hi = lut.RGBPoints[0], lut.RGBPoints[-4]     # the range over all timesteps
    a = max(abs(lo), abs(hi))
    lut.AutomaticRescaleRangeMode = "Never"
    lut.RescaleTransferFunction(-a, a)
    GetOpacityTransferFunction(name).RescaleTransferFunction(-a, a)
    return lo, hi, a


def check_view(rep, records, r, note, png, state):
    view = GetActiveViewOrCreate("RenderView")
    view.ViewSize = [1200, 900]
    view.OrientationAxesVisibility = 0
    view.Background = [1, 1, 1]
    try:
        view.UseColorPaletteForBackground = 0
    except AttributeError:
        pass

    # bonds: lines coloured on a symmetric range (strain, then axial_force for the picture)
    bonds = Show(r, view)
    for name in ("strain", "axial_force"):
        f0 = len(rep.failures)
        lo, hi, a = color_symmetric(bonds, name)
        dmin = dmax = None          # the range over every state, from the data
        for t in r.TimestepValues:
            d = output(r, t).GetCellData().GetArray(name).GetRange()
            dmin = d[0] if dmin is None else min(dmin, d[0])
            dmax = d[1] if dmax is None else max(dmax, d[1])
        if not (close(lo, dmin, 1e-9) and close(hi, dmax, 1e-9)):
            rep.fail("Rescale Over All Timesteps", None, name, f"[{lo}, {hi}] != data [{dmin}, {dmax}]")
        lut = GetColorTransferFunction(name)
        if not (close(lut.RGBPoints[0], -a, 1e-12) and close(lut.RGBPoints[-4], a, 1e-12)):
            rep.fail("RescaleTransferFunction", None, name, f"[{lut.RGBPoints[0]}, {lut.RGBPoints[-4]}] != +-{a}")
        rep.row(f"over all timesteps [{lo:.3g}, {hi:.3g}] -> +-{a:.3g}", f"{name} colour map",
                len(r.TimestepValues), f0)
    lut = GetColorTransferFunction("axial_force")
    f0 = len(rep.failures)
    bonds.SetScalarBarVisibility(view, True)
    bonds.LineWidth = 3.0
    bonds.RenderLinesAsTubes = 1

    # particles: a second Show() of r is the same representation; a pass-through filter
    # gives a second one
    if Show(r, view) is not bonds:
        rep.fail("Show(reader) twice", None, "same representation",
                 "a second Show() gave a new representation: docs/visualization.md step 4 says it does not")
    pts = PassArrays(Input=r, PointDataArrays=["ghost"])
    dots = Show(pts, view)
    if dots is bonds:
        rep.fail("PassArrays", None, "second representation", "Show(PassArrays) gave the bonds' representation")
    dots.SetRepresentationType("Points")
    ColorBy(dots, ("POINTS", "ghost"))
    glut = GetColorTransferFunction("ghost")
    glut.InterpretValuesAsCategories = 1
    glut.Annotations = ["-1", "image at x - L", "0", "particle", "1", "image at x + L"]
    glut.IndexedColors = [0.6, 0.6, 0.6, 0.1, 0.1, 0.1, 0.6, 0.6, 0.6]
    dots.SetScalarBarVisibility(view, False)
    dots.PointSize = 8.0
    dots.RenderPointsAsSpheres = 1
    label = Show(note, view)
    label.FontSize = 14
    label.Color = [0, 0, 0]
    label.WindowLocation = "Upper Right Corner"
    clock = AnnotateTime(Format="state {time:.0f}")
    stamp = Show(clock, view)
    stamp.FontSize = 14
    stamp.Color = [0, 0, 0]
    stamp.WindowLocation = "Upper Left Corner"
    if dots.Representation != "Points" or bonds.Representation != "Surface":
        rep.fail("PassArrays", None, "representations",
                 f"bonds {bonds.Representation}, particles {dots.Representation}")
    rep.row("Show twice = same rep.; PassArrays -> Points rep.", "PassArrays", 1, f0)

    # Play through every state: the time is the state, the symmetric range stays
    f0 = len(rep.failures)
    scene = GetAnimationScene()
    scene.UpdateAnimationUsingDataTimeSteps()
    scene.PlayMode = "Snap To TimeSteps"
    view.InteractionMode = "2D"
    view.ResetCamera()
    view.ViewSize = [400, 300]          # a small window: playing ~100 states takes ~10 s here
    scene.Play()
    view.ViewSize = [1200, 900]
    last = float(max(records))
    if abs(view.ViewTime - last) > 1e-9:
        rep.fail("Play", None, "last frame", f"view time {view.ViewTime}, last state {last}")
    r0, r1 = lut.RGBPoints[0], lut.RGBPoints[-4]
    if not (close(r0, -a, 1e-12) and close(r1, a, 1e-12)):
        rep.fail("Play", None, "symmetric range kept", f"[{r0}, {r1}] after Play, set [{-a}, {a}]")
    rep.row(f"Play; symmetric range [{-a:.4g}, {a:.4g}] kept", "AnimationScene", len(r.TimestepValues), f0)

    # the screenshot
    f0 = len(rep.failures)
    scene.AnimationTime = float(state)
    view.ViewTime = float(state)
    bar = GetScalarBar(lut, view)
    bar.Title = "axial force [c0]"
    bar.ComponentTitle = ""
    bar.TitleColor = [0, 0, 0]
    bar.LabelColor = [0, 0, 0]
    bar.RangeLabelFormat = "%-#6.3g"
    view.ResetCamera()
    Render(view)
    view.CameraParallelScale = 0.8 * view.CameraParallelScale
    Render(view)
    text = output(clock, float(state)).GetValue(0, 0).ToString()
    if text != f"state {state}":
        rep.fail("AnnotateTime", state, "text", f"{text!r}, expected 'state {state}'")
    SaveScreenshot(png, view, ImageResolution=[1200, 900])
    if not os.path.exists(png) or os.path.getsize(png) < 10000:
        rep.fail("SaveScreenshot", state, "png", f"{png} missing or nearly empty")
    rep.row(f"Annotate Time; screenshot of state {state}", os.path.relpath(png), 1, f0)


def yield_state(records, seams):
    """A state during yield: the most attachments by the update before it, with seam bonds."""
    states = sorted(records)
    best, most = states[-1], -1
    for k in range(1, len(states)):
        s = states[k]
        born = int(records[s]["attachments"]) - int(records[states[k - 1]]["attachments"])
        if seams.get(s) and born > most:
            best, most = s, born
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", help="a run directory written with ncdtruss run --write vtu,xdmf")
    ap.add_argument("--png", help="screenshot path (default RUN_DIR/paraview_state_SSSSSS.png)")
    ap.add_argument("--state", type=int, help="state of the screenshot (default: one during yield)")
    ap.add_argument("--pieces", action="store_true",
                    help="the series of an MPI run on strips (mpiexec -n P ncdtruss run ...): states in pieces")
    args = ap.parse_args()
    global PIECES
    PIECES = args.pieces
    rep = Report()
    records = read_records(args.run_dir)
    n = particles(args.run_dir)
    clock = [time.time()]
    seams = check_readers(rep, args.run_dir, records, n)
    clock.append(time.time())
    f0 = len(rep.failures)
    last = records[max(records)]
    content = (f"{last['detachments']} detachments, {last['attachments']} attachments, "
               f"up to {max([v or 0 for v in seams.values()] or [0])} seam bonds a state")
    if int(last["detachments"]) == 0 or int(last["attachments"]) == 0 or not any(seams.values()):
        rep.fail("records.csv", None, "test coverage", f"the series needs detachments, attachments and seam "
                                                       f"bonds to test anything: {content}")
    rep.row(f"the run has {content}", "records.csv + series", len(records), f0)
    if not seams:
        rep.fail("PVDReader", None, "read", "no state read; the filter checks need it")
    else:
        r, note = check_filters(rep, args.run_dir, records, n, seams)
        clock.append(time.time())
        state = args.state if args.state is not None else yield_state(records, seams)
        png = args.png or os.path.join(args.run_dir, f"paraview_state_{state:06d}.png")
        check_view(rep, records, r, note, png, state)
        clock.append(time.time())
    parts = ", ".join(f"{k} {b - a:.1f} s" for k, a, b in zip(("readers", "filters", "view"), clock, clock[1:]))
    print()
    print(f"ParaView check of {args.run_dir}: {len(records)} states, {n} particles ({parts})")
    rep.print()
    code = 0
    if rep.failures:
        print(f"\n{len(rep.failures)} failure(s):")
        for f in rep.failures[:50]:
            print("  " + f)
        if len(rep.failures) > 50:
            print(f"  ... and {len(rep.failures) - 50} more")
        code = 1
    else:
        print("all ParaView checks passed")
    # leave without ParaView's teardown: under xvfb it can print X errors (GLXBadContext)
    # after everything is done; the exit status is the checks' alone
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
