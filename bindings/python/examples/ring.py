"""A vortex ring's self-induced velocity with vortex_fmm: FMM against the direct sum."""
import numpy as np
import vortex_fmm as vf

n = 20_000                                   # particles on a ring of radius R = 1, circulation 1
phi = 2 * np.pi * (np.arange(n) + 0.5) / n
ds = 2 * np.pi / n
x = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)              # (n, 3)
alpha = ds * np.stack([-np.sin(phi), np.cos(phi), np.zeros(n)], axis=1)    # α = Γ ds t̂
sigma = 4 * ds                                                             # Gaussian core: 4 spacings

fmm = vf.Fmm("gaussian", sigma=sigma, tol=1e-6)      # or order=10, theta=0.5; keep it for time steps
u, grad_u = fmm.evaluate(x, alpha, gradient=True)    # (n, 3) and (n, 3, 3), grad_u[p, i, j] = ∂u_i/∂x_j
u_direct, _ = vf.direct(x, alpha, sigma=sigma)       # the O(n²) oracle

err = np.linalg.norm(u - u_direct) / np.linalg.norm(u_direct)
s = fmm.stats
print(f"Python: n = {n}, FMM p = {s['order']} theta = {s['theta']} leaf = {s['leaf_size']}: "
      f"{s['t_total_s']:.3f} s, error vs direct {err:.2e} (engine's estimate {s['est_err_u']:.2e})")
print(f"Python: mean axial velocity on the centre line {u[:, 2].mean():.5f}")

# One blade of a five-bladed rotor plus four rotated images (the targets stay in the blade):
sector = x[phi < 2 * np.pi / 5]
u_sector, _ = fmm.evaluate(sector, alpha[phi < 2 * np.pi / 5], images=vf.Images.rotational(5))
print(f"Python: one fifth + rot:5 images reproduces the ring to "
      f"{np.linalg.norm(u_sector - u[phi < 2 * np.pi / 5]) / np.linalg.norm(u[phi < 2 * np.pi / 5]):.1e}")
assert err <= 1e-6
