"""Passing PETSc options: solvers, monitors and tolerances from the options database.

Every PETSc object of ncdtruss has the options prefix `ncd_`, so any SNES/KSP/PC
option works as -ncd_<option>. From the shell they go on the command line:

    ncdtruss run -ncd_snes_monitor -ncd_pc_factor_mat_solver_type mumps

From Python, hand them to ncdtruss.init_petsc before the first run (PETSc reads its
command line once, at initialisation); later, PETSc.Options() can still insert more.

Run:  python examples/03_petsc_options.py
"""
import time

import ncdtruss

PETSc = ncdtruss.init_petsc(["-ncd_snes_converged_reason"])

cfg = ncdtruss.Config()
cfg.load.targets = [0.0, -0.005]     # a short elastic loading, so the output stays short
cfg.load.increments = 3

print("default solver (Newton + backtracking line search, direct LU):")
ref = ncdtruss.run(cfg)

opts = PETSc.Options()
opts["ncd_ksp_type"] = "gmres"       # a Krylov solver with an ILU preconditioner instead
opts["ncd_pc_type"] = "ilu"
opts["ncd_ksp_rtol"] = 1e-12
opts["ncd_ksp_converged_reason"] = None
print("\nGMRES + ILU:")
t = time.perf_counter()
alt = ncdtruss.run(cfg)
print(f"  {time.perf_counter() - t:.3f} s")
for key in ("ncd_ksp_type", "ncd_pc_type", "ncd_ksp_rtol", "ncd_ksp_converged_reason"):
    opts.delValue(key)

diff = abs(alt["eps22"][-1] - ref["eps22"][-1])
print(f"\neps22 at the end: {ref['eps22'][-1]:.12f} (LU) vs {alt['eps22'][-1]:.12f} (GMRES), "
      f"difference {diff:.1e}")

# Things to try:
# - -ncd_pc_factor_mat_solver_type mumps, -ncd_snes_type newtontr, -ncd_snes_monitor;
# - -ncd_snes_rtol 1e-6 and see how much the answer moves.
