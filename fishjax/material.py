"""Compressible neo-Hookean material with active strain (docs/method.md 2.3; [S] eqs. 1-2, 6, 14).

Multiplicative split ``F = F_e F_a`` with ``F_a = diag(lambda_a, 1/lambda_a)`` in the body
axes, so ``B_e = F C_a^{-1} F^T`` with ``C_a^{-1} = diag(lambda_a^-2, lambda_a^2)``. The
stored energy per reference area

    W = G/2 (tr(F C_a^{-1} F^T) - 2)  +  [ -G ln J + K0/2 (ln J)^2 ]
        `------ isochoric part -----'    `---- volumetric part ---'

gives the first Piola stress ``P = G (F C_a^{-1} - F^{-T}) + K0 ln J F^{-T}``, i.e. the
seed's Kirchhoff stress ``tau = G (B_e - I) + K0 ln J I``. The two parts are integrated
with the mesh's ``iso`` and ``vol`` quadrature sets (selective-reduced integration for
the default element). Lengths in body lengths; stresses in rho_f U_c^2.

Internal nodal forces are hand-coded, ``f_a = -sum_q w_q P(F_q) grad N_a``, and tested
against ``-jax.grad`` of the total energy. The functions the coupled step calls every step
(:func:`internal_forces`, :func:`strain_energy`) work on the four components of F as
separate ``(nq, Ne)`` arrays, the element axis last (:func:`_components`): XLA's CPU code
for arrays whose last two axes are the 2 x 2 of a tensor is several times slower
(measured at h_E = 1/128, 1280 elements: the strain energy 1.10 ms against 0.05 ms, the
forces 0.37 ms against 0.12 ms).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .mesh import FEMesh, Quadrature
from .params import check_range


class Material(eqx.Module):
    """Traced material parameters: shear modulus ``G`` (> 0) and bulk-like modulus ``K0``
    (>= 0), both in units of rho_f U_c^2. Seed: G = 1000, K0 = 1e4."""

    G: jax.Array
    K0: jax.Array

    def __check_init__(self):
        check_range("G", self.G, lo=0, lo_open=True, allowed="> 0")
        check_range("K0", self.K0, lo=0, allowed=">= 0")


def deformation_gradient(q: Quadrature, x):
    """``F = sum_a x_a (x) grad N_a`` at every point, (Ne, nq, 2, 2), from nodes x (Nn, 2)
    (plus the constant ``q.F0`` of elements that wrap around a periodic mesh)."""
    F = jnp.einsum("eai,eqaj->eqij", x[q.conn], jnp.asarray(q.dN, x.dtype))
    return F if q.F0 is None else F + jnp.asarray(q.F0, x.dtype)


def _det(F):
    return F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]


def isochoric_energy_density(F, lam, G):
    """``G/2 (tr(F C_a^{-1} F^T) - 2)`` with ``C_a^{-1} = diag(lam^-2, lam^2)``; ``lam=None``
    is a passive material (``C_a = I``, ``tr(F F^T)``)."""
    if lam is None:
        return 0.5 * G * (jnp.sum(F**2, axis=(-2, -1)) - 2)
    tr = (F[..., 0, 0] ** 2 + F[..., 1, 0] ** 2) / lam**2 + (F[..., 0, 1] ** 2 + F[..., 1, 1] ** 2) * lam**2
    return 0.5 * G * (tr - 2)


def volumetric_energy_density(F, G, K0):
    """``-G ln J + K0/2 (ln J)^2``."""
    lnj = jnp.log(_det(F))
    return -G * lnj + 0.5 * K0 * lnj**2


def total_energy(mesh: FEMesh, x, material: Material, lam_iso, lam_vol=None):
    """Total elastic energy (per unit depth) of the configuration ``x`` (Nn, 2).

    `lam_iso`, `lam_vol`: active stretch at the ``iso`` and ``vol`` points, shapes
    (Ne, nq), or ``None`` for a passive body; the volumetric part does not depend on it
    (``det F_a = 1``).
    """
    del lam_vol
    Fi = deformation_gradient(mesh.iso, x)
    Fv = Fi if mesh.vol is mesh.iso else deformation_gradient(mesh.vol, x)
    wi, wv = jnp.asarray(mesh.iso.w, x.dtype), jnp.asarray(mesh.vol.w, x.dtype)
    return (jnp.sum(wi * isochoric_energy_density(Fi, lam_iso, material.G))
            + jnp.sum(wv * volumetric_energy_density(Fv, material.G, material.K0)))


def _components(q: Quadrature, x):
    """``((F00, F01), (F10, F11))`` at every point, each (nq, Ne) (element axis last), and
    the shape-function gradients ``(dN_0, dN_1)``, each (nq, nen, Ne), as arrays."""
    dN = [jnp.asarray(np.moveaxis(q.dN[..., j], 0, -1), x.dtype) for j in range(2)]
    conn = q.conn.T                                                           # (nen, Ne)
    xs = [x[:, i][conn] for i in range(2)]
    F = [[sum(xs[i][a] * dN[j][:, a] for a in range(conn.shape[0])) for j in range(2)]
         for i in range(2)]
    if q.F0 is not None:
        F = [[F[i][j] + jnp.asarray(q.F0[..., i, j].T, x.dtype) for j in range(2)] for i in range(2)]
    return F, dN


def _nodal(mesh: FEMesh, q: Quadrature, P, dN, dtype):
    """``-sum_q w_q P grad N_a`` assembled to nodes, (Nn, 2), from the components ``P[i][j]``
    (nq, Ne) of a stress at the points of ``q``."""
    w = jnp.asarray(q.w.T, dtype)
    fe = [-jnp.sum(w[:, None] * (P[i][0][:, None] * dN[0] + P[i][1][:, None] * dN[1]), axis=0)
          for i in range(2)]                                                  # (nen, Ne) each
    return jnp.zeros((mesh.n_nodes, 2), dtype).at[q.conn].add(jnp.stack(fe, -1).swapaxes(0, 1))


def internal_forces(mesh: FEMesh, x, material: Material, lam_iso):
    """Internal nodal forces ``-dPi/dx`` (Nn, 2); they sum to zero and exert no torque.
    ``lam_iso=None``: a passive body (no active strain term in the compiled function)."""
    Fi, dNi = _components(mesh.iso, x)
    if lam_iso is None:
        P = [[material.G * Fi[i][j] for j in range(2)] for i in range(2)]
    else:                                                                     # G F C_a^-1
        c = (1 / lam_iso.T**2, lam_iso.T**2)
        P = [[material.G * Fi[i][j] * c[j] for j in range(2)] for i in range(2)]
    f = _nodal(mesh, mesh.iso, P, dNi, x.dtype)
    Fv, dNv = (Fi, dNi) if mesh.vol is mesh.iso else _components(mesh.vol, x)
    (a, b), (c, d) = Fv
    J = a * d - b * c
    coef = (material.K0 * jnp.log(J) - material.G) / J                       # times F^-T J
    P = [[coef * d, -coef * c], [-coef * b, coef * a]]
    return f + _nodal(mesh, mesh.vol, P, dNv, x.dtype)


def kirchhoff_stress(F, lam, material: Material):
    """``tau = G (B_e - I) + K0 ln J I`` at points, (..., 2, 2)."""
    cinv = jnp.stack([1 / lam**2, lam**2], axis=-1)
    Be = jnp.einsum("...ik,...k,...jk->...ij", F, cinv, F)
    eye = jnp.eye(2, dtype=F.dtype)
    return material.G * (Be - eye) + (material.K0 * jnp.log(_det(F)))[..., None, None] * eye


def strain_energy(mesh: FEMesh, x, material: Material, lam_iso, isochoric: bool = True):
    """The seed's strain-energy objective ``E = int G (tr B_e - 2) dV`` ([S] eq. 14 and the
    line after it: no factor 1/2, "for an incompressible neo-Hookean material"), over the
    reference area with the ``iso`` points.

    **[R]** The penalty solid is only nearly incompressible, and ``tr B_e - 2`` has a
    first-order part ``2 (J - 1)`` that changes sign with J and swamps the bending energy at
    K0 = 1e4. With ``isochoric=True`` (default) the integrand is ``G (tr(J^-1 B_e) - 2)``,
    which is >= 0 and equals the seed's expression wherever J = 1; ``isochoric=False`` gives
    the literal formula."""
    ((a, b), (c, d)), _ = _components(mesh.iso, x)
    if lam_iso is None:
        tr = a**2 + b**2 + c**2 + d**2
    else:
        lam = lam_iso.T
        tr = (a**2 + c**2) / lam**2 + (b**2 + d**2) * lam**2
    dens = material.G * (tr - 2)
    if isochoric:
        dens = (dens + 2 * material.G) / (a * d - b * c) - 2 * material.G
    return jnp.sum(jnp.asarray(mesh.iso.w.T, x.dtype) * dens)


def jacobians(mesh: FEMesh, x):
    """``J = det F`` at the ``iso`` points, (Ne, nq)."""
    return _det(deformation_gradient(mesh.iso, x))


def element_tangents(mesh: FEMesh, x, material: Material, lam_iso):
    """Element tangent stiffness matrices ``K_e = d^2 Pi_e / dx_e^2``, (Ne, 2 nen, 2 nen)
    with local dofs ordered ``(node a, component i)``, the exact Hessian of
    :func:`total_energy` (so ``K = -d(internal_forces)/dx`` assembled).

    - isochoric part, quadratic in F: ``K[a i, b k] = delta_ik sum_q w_q G sum_J
      c_J dN_aJ dN_bJ`` with ``c = (lambda_a^-2, lambda_a^2)``: independent of x;
    - volumetric part ``W(J) = -G ln J + K0/2 (ln J)^2`` at its points:
      ``w [W''(J) g g^T + W'(J) H]`` with ``g = dJ/dx_e = cof(F) : grad N`` and ``H =
      d^2 J / dx_e^2`` (J is bilinear in x in 2D, so H depends only on grad N):
      ``H[a 0, b 1] = dN_a0 dN_b1 - dN_a1 dN_b0``, ``H[a 1, b 0] = H[b 0, a 1]``.
    """
    dtype = x.dtype
    iso, vol = mesh.iso, mesh.vol
    dN = jnp.asarray(iso.dN, dtype)
    wi = jnp.asarray(iso.w, dtype)
    if lam_iso is None:                                                      # passive: c = (1, 1)
        k_iso = material.G * jnp.einsum("eq,eqaj,eqbj->eab", wi, dN, dN)
    else:
        c = jnp.stack([1 / lam_iso**2, lam_iso**2], axis=-1)                 # (Ne, nq, 2)
        k_iso = material.G * jnp.einsum("eq,eqaj,eqj,eqbj->eab", wi, dN, c, dN)
    nen = k_iso.shape[-1]
    eye = jnp.eye(2, dtype=dtype)
    K = jnp.einsum("eab,ik->eaibk", k_iso, eye)
    dNv = jnp.asarray(vol.dN, dtype)
    F = deformation_gradient(vol, x)
    J = _det(F)
    lnj = jnp.log(J)
    d1 = (material.K0 * lnj - material.G) / J                               # W'(J)
    d2 = (material.G + material.K0 * (1 - lnj)) / J**2                      # W''(J)
    cof = jnp.stack([jnp.stack([F[..., 1, 1], -F[..., 1, 0]], -1),
                     jnp.stack([-F[..., 0, 1], F[..., 0, 0]], -1)], -2)     # dJ/dF
    g = jnp.einsum("eqij,eqaj->eqai", cof, dNv)                              # (Ne, nqv, nen, 2)
    q = dNv[..., :, None, 0] * dNv[..., None, :, 1] - dNv[..., :, None, 1] * dNv[..., None, :, 0]
    H = jnp.zeros(q.shape[:-2] + (nen, 2, nen, 2), dtype)
    H = H.at[..., :, 0, :, 1].set(q).at[..., :, 1, :, 0].set(jnp.swapaxes(q, -1, -2))
    wv = jnp.asarray(vol.w, dtype)
    K = K + jnp.einsum("eq,eqai,eqbk->eaibk", wv * d2, g, g) + jnp.einsum("eq,eqaibk->eaibk", wv * d1, H)
    return K.reshape(K.shape[0], 2 * nen, 2 * nen)
