"""A specimen read from a file of particle positions.

Any arrangement with one particle per cell of an nx x ny grid can be loaded from CSV
(columns x, y) or NPZ (array `positions`); the cells are inferred from the positions
(cell size ax x ay). Here we write such a file ourselves: an ordered lattice with one
column of particles pushed sideways, a "defect" - and run it.

Run:  python examples/02_positions_file.py [OUTPUT_DIR]
"""
import os
import sys

import numpy as np

import ncdtruss
from ncdtruss.io.files import write_run

out = sys.argv[1] if len(sys.argv) > 1 else "output/examples/positions"
os.makedirs(out, exist_ok=True)

nx, ny = 8, 8
j, i = np.divmod(np.arange(nx * ny), nx)
x = i + 0.5
y = j + 0.5
x[i == 3] += 0.3                     # the defect column, still inside its cells
path = os.path.join(out, "defect.csv")
np.savetxt(path, np.column_stack([x, y]), delimiter=",", header="x,y", comments="")

cfg = ncdtruss.Config()
cfg.specimen.positions = path        # nx, ny come from the file
cfg.load.targets = [0.0, -0.02, 0.0]
result = ncdtruss.run(cfg)
s = result.summary
print(f"read {s['particles']} particles from {path}")
print(f"outcome {s['outcome']}: E22 = {s['E22']:.4f} c0/ax, nu = {s['nu']:.4f}, "
      f"{s['detachments']} detachments, {s['attachments']} attachments")
print(f"residual eps22 = {s['residual_eps22']:.5f}, plastic energy = {s['plastic_energy']:.3e}")
write_run(result, os.path.join(out, "run"), cfg)

# Things to try:
# - the same from the shell: ncdtruss run --set specimen.positions=<file>
# - move a particle into its neighbour's cell: the reader names the line and cell.
