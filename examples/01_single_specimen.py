"""One NCD specimen from Python, start to finish.

A 10 x 10 specimen with disorder lambda = 0.5 goes through the paper's uniaxial
compression-unloading cycle (0 -> sigma_c -> 0 under stress control). Each load
increment solves the elastic equilibrium of the frozen bond set with PETSc's SNES,
then detaches bonds strained beyond S and attaches pairs that came within R.

Run:  python examples/01_single_specimen.py [OUTPUT_DIR]
"""
import sys

import numpy as np

import ncdtruss
from ncdtruss.io.files import write_run

# The configuration holds the paper's defaults; change what you need.
cfg = ncdtruss.Config()
cfg.specimen.disorder = 0.5          # lambda
cfg.specimen.seed = 0
cfg.material.detach_strain = 0.005   # S
cfg.load.targets = [0.0, -0.015, 0.0]  # sigma22 in c0/ax: load, then unload
cfg.load.increments = 100            # per branch

result = ncdtruss.run(cfg)
s = result.summary
print(f"outcome: {s['outcome']}, initial E22 = {s['E22']:.5f} c0/ax, nu = {s['nu']:.4f}")
print(f"bonds: {s['initial_bonds']} -> {s['final_bonds']}, "
      f"{s['detachments']} detachments, {s['attachments']} attachments")

# Records are arrays, one entry per equilibrium state.
sig, e11, e22 = result["sigma22"], result["eps11"], result["eps22"]
print("\n  state   sigma22 [c0/ax]   sigma22 [VfE]     eps22       eps11   bonds")
for k in np.linspace(0, len(sig) - 1, 12).astype(int):
    print(f"{k:7d} {sig[k]:14.6f} {result['sigma22_norm'][k]:14.6f} {e22[k]:11.6f} {e11[k]:11.6f} "
          f"{result['bonds'][k]:6d}")
print(f"\nresidual strains: eps11 = {s['residual_eps11']:.5f}, eps22 = {s['residual_eps22']:.5f}; "
      f"plastic energy W - U = {s['plastic_energy']:.3e} c0 ax")

out = sys.argv[1] if len(sys.argv) > 1 else "output/examples/single"
write_run(result, out, cfg)
print(f"records written to {out}/")

# Things to try:
# - cfg.scheme.name = "staggered" (the paper's scheme) and compare residual strains;
# - cfg.load.control = "strain"; cfg.load.targets = [0.0, -0.04] to follow the
#   response past the peak stress, where stress control has no equilibrium;
# - a bigger specimen: cfg.specimen.nx = cfg.specimen.ny = 40.
