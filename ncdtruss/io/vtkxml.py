"""VTK XML unstructured grids written by hand: zlib-compressed *appended* raw data (issue 13).

A ``.vtu`` written here is what VTK's own ``vtkXMLUnstructuredGridWriter`` writes with
``SetDataModeToAppended``, ``EncodeAppendedDataOff`` and its zlib compressor:

* ``<VTKFile type="UnstructuredGrid" version="1.0" byte_order=... header_type="UInt64"
  compressor="vtkZLibDataCompressor">``;
* every array of the piece is a ``<DataArray ... format="appended" offset="K"/>``, K the
  byte offset of its data after the ``_`` that opens ``<AppendedData encoding="raw">``;
* an array's data is its bytes cut into blocks of :data:`BLOCK` bytes (the last one
  shorter), each compressed on its own with zlib, after a header of UInt64 values
  ``[number of blocks, block size, size of the last block if partial else 0, compressed
  size of block 1, ..., of block N]`` (VTK's XML file format documentation, "Compressed
  Data"); an empty array has the header ``[0, BLOCK, 0]`` and no block;
* the field data (one value per name: the state, load, stresses, ...) stays inline as
  ASCII ``DataArray`` elements: VTK reads them from the ``FieldData`` element of the grid,
  and ASCII keeps every digit of ``repr``.

The raw bytes make the file binary, not XML: VTK's readers (ParaView, pyvista) and meshio's
VTU reader read it; Python's XML parser does not. The appended section ends with a newline
before ``</AppendedData>`` (meshio's reader needs it; VTK ignores whitespace after the data).

A parallel file (``.pvtu``, :func:`pvtu_text`) lists the pieces and declares their arrays
(``PPoints``, ``PPointData``, ``PCellData``); each piece is a ``.vtu`` of the above kind.
"""
from __future__ import annotations

import sys
import zlib

import numpy as np

from .files import atomic_write_chunks

BLOCK = 32768
# zlib level 1: on a 10^5-particle state (benchmarks/series_size.py, the table "levels")
# the arrays compress to 15.07 MB in 0.33 s at level 1, to 14.79 MB in 0.80 s at level 6
# (zlib's default): 1.9 % larger, 2.4 x faster; levels 2 and 3 are no better than 1. The
# floats' mantissas are noise to zlib, so a higher level buys almost nothing.
LEVEL = 1
# An array whose first block does not shrink below this fraction at LEVEL is stored (zlib
# level 0, still a zlib stream): the bond forces, strains and rest lengths shrink by 4-6 %
# only; storing them takes the state to 0.19 s (-40 %) for 15.45 MB (+2.5 %).
STORE_ABOVE = 0.9

VTK_TYPE = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32", np.dtype(np.int32): "Int32",
            np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8"}
ENDIAN = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
VTK_LINE = 3


def compressed(a, level=LEVEL, block=BLOCK, store_above=STORE_ABOVE) -> list:
    """The appended data of one array: [header bytes, compressed block, ...] (see the module
    docstring). The array is written in its own dtype and C order; stored (level 0) when
    its first block does not shrink below ``store_above`` of its size (1: never)."""
    if level not in range(0, 10):
        raise ValueError(f"zlib level {level!r}: expected an integer 0..9")
    raw = memoryview(np.ascontiguousarray(a).reshape(-1).view(np.uint8))
    size = len(raw)
    starts = range(0, size, block)
    blocks = []
    for k in starts:                       # a loop over 32 kB blocks, not over particles
        piece = raw[k:k + block]
        z = zlib.compress(piece, level)
        if k == 0 and level > 0 and len(z) > store_above * len(piece):
            level = 0
            z = zlib.compress(piece, 0)
        blocks.append(z)
    last = size % block
    header = np.array([len(blocks), block, last] + [len(z) for z in blocks], np.uint64)
    return [header.tobytes()] + blocks


def _attrs(name, a, ncomp):
    nm = f' Name="{name}"' if name else ""
    return f'type="{VTK_TYPE[a.dtype]}"{nm} NumberOfComponents="{ncomp}"'


def _ncomp(a):
    return a.shape[1] if a.ndim == 2 else 1


def _field_data(values) -> list:
    if not values:
        return []
    out = ["<FieldData>"]
    for k, v in values.items():
        kind = "Int64" if isinstance(v, (int, np.integer)) else "Float64"
        out.append(f'<DataArray type="{kind}" Name="{k}" NumberOfTuples="1" format="ascii">{v!r}</DataArray>')
    out.append("</FieldData>")
    return out


def grid_arrays(points, cells):
    """The structure arrays of a grid of two-node line cells: (points as Float64 (p, 3),
    connectivity, offsets, types)."""
    c = np.asarray(cells)
    return (np.asarray(points, np.float64), c.reshape(-1).astype(np.int64),
            2 * np.arange(1, len(c) + 1, dtype=np.int64), np.full(len(c), VTK_LINE, np.uint8))


def vtu_chunks(points, cells, point_data, cell_data, field_data=None, global_ids=(None, None),
               level=LEVEL) -> list:
    """The bytes of a compressed appended ``.vtu`` of line cells, as a list of chunks.

    points (p, 3), cells (c, 2) point indices; point_data / cell_data: {name: array with one
    row per point / cell}; field_data: {name: one int or float}; global_ids: the names of a
    point and of a cell array to declare as VTK's ``GlobalIds`` (None: none).

    The appended section holds the arrays in the reverse of their order in the XML. VTK
    reads each at its offset, whatever the order; meshio 5.3's reader of raw appended data
    looks each array up by its offset among elements whose offsets it has already
    rewritten (to base64 positions), and picks a wrong one when an old and a new offset
    coincide, unless the element it wants comes first in the XML, which this order makes
    sure of."""
    p, conn, offsets, types = grid_arrays(points, cells)
    arrays = [("Points", p, 3), ("connectivity", conn, 1), ("offsets", offsets, 1), ("types", types, 1)]
    arrays += [(k, v, None) for k, v in point_data.items()] + [(k, v, None) for k, v in cell_data.items()]
    data, tags, at = [], [None] * len(arrays), 0
    for k in reversed(range(len(arrays))):
        name, a, ncomp = arrays[k]
        a = np.ascontiguousarray(a)
        if a.dtype not in VTK_TYPE:
            raise TypeError(f"array {name!r}: dtype {a.dtype} has no VTK type here; use one of "
                            f"{sorted(str(t) for t in VTK_TYPE)}")
        tags[k] = f'<DataArray {_attrs(name, a, ncomp or _ncomp(a))} format="appended" offset="{at}"/>'
        chunks = compressed(a, level)
        data += chunks
        at += sum(len(c) for c in chunks)
    npd = len(point_data)
    out = ['<?xml version="1.0"?>',
           f'<VTKFile type="UnstructuredGrid" version="1.0" byte_order="{ENDIAN}" header_type="UInt64" '
           'compressor="vtkZLibDataCompressor">', "<UnstructuredGrid>"]
    out += _field_data(field_data)
    out += [f'<Piece NumberOfPoints="{len(p)}" NumberOfCells="{len(types)}">', "<Points>", tags[0], "</Points>",
            "<Cells>", *tags[1:4], "</Cells>"]
    for tag, span, gid in (("PointData", tags[4:4 + npd], global_ids[0]), ("CellData", tags[4 + npd:], global_ids[1])):
        out += [f'<{tag} GlobalIds="{gid}">' if gid else f"<{tag}>", *span, f"</{tag}>"]
    out += ["</Piece>", "</UnstructuredGrid>", '<AppendedData encoding="raw">', "_"]
    return ["\n".join(out).encode()] + data + [b"\n</AppendedData>\n</VTKFile>\n"]


def write_vtu(path, points, cells, point_data, cell_data, field_data=None, global_ids=(None, None),
              level=LEVEL) -> int:
    """Write a compressed appended ``.vtu`` (:func:`vtu_chunks`) atomically; returns its size."""
    chunks = vtu_chunks(points, cells, point_data, cell_data, field_data, global_ids, level)
    atomic_write_chunks(path, chunks, tidy=False)
    return sum(len(c) for c in chunks)


def pvtu_text(point_data, cell_data, sources, global_ids=(None, None)) -> str:
    """A ``.pvtu`` that lists the pieces ``sources`` (paths relative to it) and declares the
    arrays they hold: ``point_data`` / ``cell_data`` are {name: an array of that name (its
    dtype and number of components are used)}."""
    out = ['<?xml version="1.0"?>',
           f'<VTKFile type="PUnstructuredGrid" version="1.0" byte_order="{ENDIAN}" header_type="UInt64">',
           '<PUnstructuredGrid GhostLevel="0">',
           '<PPoints><PDataArray type="Float64" Name="Points" NumberOfComponents="3"/></PPoints>']
    for tag, data, gid in (("PPointData", point_data, global_ids[0]), ("PCellData", cell_data, global_ids[1])):
        out.append(f'<{tag} GlobalIds="{gid}">' if gid else f"<{tag}>")
        out.extend(f"<PDataArray {_attrs(k, np.asarray(v), _ncomp(np.asarray(v)))}/>" for k, v in data.items())
        out.append(f"</{tag}>")
    out.extend(f'<Piece Source="{s}"/>' for s in sources)
    out += ["</PUnstructuredGrid>", "</VTKFile>", ""]
    return "\n".join(out)
