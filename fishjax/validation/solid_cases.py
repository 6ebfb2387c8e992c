"""Validation of the active-strain neo-Hookean beam: patch tests, exact arcs and the
bimetal bending of a free strip (docs/validation.md)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..actuation import Constant, check_amplitudes
from ..beam import BeamGeometry, make_beam_mesh
from ..material import (Material, deformation_gradient, internal_forces, kirchhoff_stress,
                        strain_energy, total_energy)
from ..solid import fit_circle, solve_equilibrium
from .registry import case, result

#: kappa h / alpha of a free strip with eigenstrain -alpha exp(-(h - Y)/d0), d0 = h/3
#: (Timoshenko bimetal theory).
LINEAR_KAPPA_H_OVER_ALPHA = 12 * ((1 / 6) * (1 - np.exp(-3)) - (1 / 9) * (1 - np.exp(-3) * 4))


def _material(G, K0):
    return Material(G=jnp.asarray(G, float), K0=jnp.asarray(K0, float))


def _strip(thickness=0.05, length=1.0):
    """A long strip active over all but its ends (L/h = 20 by default)."""
    return BeamGeometry(length=length, thickness=thickness, delta=0.9 * length,
                        head=0.05 * length)


def _central_curvature(mesh, x, lo=0.3, hi=0.7):
    """Curvature of a circle fitted to the deformed midline over lo < s/L < hi."""
    s = mesh.s[mesh.right] / mesh.geometry.length
    return fit_circle(mesh.midline(np.asarray(x))[(s > lo) & (s < hi)])[0]


@case("patch-stretch", "Affine stretch of the beam mesh: uniform stress, no interior forces")
def patch_stretch(element: str = "q1-sri", G: float = 1e3, K0: float = 1e4):
    """Nodes moved by ``x = F0 X`` with a non-symmetric ``F0`` and no actuation: the
    Kirchhoff stress equals ``G (F0 F0^T - I) + K0 ln(det F0) I`` at every quadrature
    point and the interior nodes carry no force (a uniform stress is in equilibrium)."""
    mesh = make_beam_mesh(BeamGeometry(), 40, 4, element)
    mat = _material(G, K0)
    F0 = np.array([[1.08, 0.05], [-0.03, 0.96]])
    x = jnp.asarray(mesh.X @ F0.T)
    lam = jnp.ones_like(jnp.asarray(mesh.iso.w))
    tau = np.asarray(kirchhoff_stress(deformation_gradient(mesh.iso, x), lam, mat))
    exact = G * (F0 @ F0.T - np.eye(2)) + K0 * np.log(np.linalg.det(F0)) * np.eye(2)
    f = np.asarray(internal_forces(mesh, x, mat, lam))
    boundary = np.unique(np.concatenate([mesh.right, mesh.left, mesh.head_face, mesh.tail_face]))
    interior = np.setdiff1d(np.arange(mesh.n_nodes), boundary)
    metrics = {"stress_error": float(np.max(np.abs(tau - exact)) / np.max(np.abs(exact))),
               "interior_force": float(np.max(np.abs(f[interior])) / np.max(np.abs(f[boundary]))),
               "net_force": float(np.max(np.abs(f.sum(0))) / np.max(np.abs(f)))}
    bands = {k: [0.0, 1e-12] for k in metrics}
    return result("patch-stretch", metrics, bands,
                  {"element": element, "G": G, "K0": K0, "F0": F0, "mesh": "40 x 4"})


@case("patch-rotation", "Rigid rotation (90 degrees, and 1000 small increments): zero stress, "
      "zero energy")
def patch_rotation(element: str = "q1-sri", G: float = 1e3, K0: float = 1e4):
    """Objectivity of ``tau(F_e)``: a rigid rotation of the reference mesh, applied at once
    (90 degrees) and as 1000 composed increments of 0.09 degrees, leaves stress, forces and
    energy at round-off."""
    mesh = make_beam_mesh(BeamGeometry(), 40, 4, element)
    mat = _material(G, K0)
    lam = jnp.ones_like(jnp.asarray(mesh.iso.w))
    out = {}
    for name, (angle, n) in {"quarter_turn": (np.pi / 2, 1), "increments": (np.pi / 2000, 1000)}.items():
        R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        x = mesh.X.copy()
        for _ in range(n):
            x = x @ R.T
        x = jnp.asarray(x + np.array([0.3, -0.7]))
        tau = kirchhoff_stress(deformation_gradient(mesh.iso, x), lam, mat)
        out[f"{name}_stress"] = float(jnp.max(jnp.abs(tau)) / G)
        out[f"{name}_energy"] = float(abs(total_energy(mesh, x, mat, lam)) / G)
        out[f"{name}_force"] = float(jnp.max(jnp.abs(internal_forces(mesh, x, mat, lam))) / G)
    bands = {k: [0.0, 1e-10] for k in out}
    return result("patch-rotation", out, bands, {"element": element, "G": G, "K0": K0})


@case("compatible-arc", "Compatible active strain lambda_a^2 = 1 + 2 kappa0 y: the free strip "
      "relaxes to a stress-free arc of curvature kappa0")
def compatible_arc(kappa0: float = 2.0, element: str = "q1-sri", across=(2, 4, 8),
                   G: float = 1e3, K0: float = 1e4):
    """``F_a = diag(sqrt(1 + 2 kappa0 y), 1/sqrt(...))``, y from the midline, is compatible:
    the exact solution is a circular arc with midline stretch 1 and zero elastic energy
    (Timoshenko bimetal theory). The FE error of the curvature fitted to the material midline falls
    with the mesh, and so does the elastic energy left in the bent strip."""
    # this stretch field replaces the seed's profile, so d0 plays no part: d0 = h lets the
    # coarsest mesh have two elements across
    geom = BeamGeometry(length=1.0, thickness=0.05, delta=0.9, head=0.05, d0=0.05)
    errs, energies = [], []
    for m in across:
        mesh = make_beam_mesh(geom, int(20 * m), m, element)
        lam = np.sqrt(1 + 2 * kappa0 * (mesh.iso.Y - geom.thickness / 2))
        x, _ = solve_equilibrium(mesh, _material(G, K0), lam, n_load=2)
        s = mesh.s[mesh.right]
        k, _ = fit_circle(mesh.midline(x)[(s > 0.02) & (s < 0.98)])
        errs.append(abs(k / kappa0 - 1))
        # elastic energy relative to the energy of the same strain held straight
        e_bent = float(strain_energy(mesh, jnp.asarray(x), _material(G, K0), jnp.asarray(lam)))
        e_flat = float(strain_energy(mesh, jnp.asarray(mesh.X), _material(G, K0), jnp.asarray(lam)))
        energies.append(e_bent / e_flat)
    order = float(np.log2(errs[-2] / errs[-1]))
    metrics = {"kappa_error": errs[-1], "kappa_errors": errs, "order": order,
               "energy_over_straight": energies[-1], "energies_over_straight": energies,
               "energy_order": float(np.log2(energies[-2] / energies[-1]))}
    bands = {"kappa_error": [0.0, 1e-3], "order": [1.5, None], "energy_order": [1.8, None]}
    return result("compatible-arc", metrics, bands,
                  {"kappa0": kappa0, "element": element, "n_across": list(across),
                   "n_along": [20 * m for m in across], "G": G, "K0": K0, "h": 0.05})


@case("active-bending", "Free strip under constant one-face contraction: kappa h / alpha "
      "against beam theory (0.8326 for d0 = h/3)",
      {"alpha": (float, "contraction amplitude in [0, 1)"),
       "element": (str, "'q1-sri', 'q1' or 'p1'")})
def active_bending(alpha: float = 0.01, element: str = "q1-sri", across=(4, 8, 16),
                   G: float = 1e3, K0: float = 1e4, K0_alt: float = 1e5):
    """Strip L/h = 20, active over 0.05 < s/L < 0.95, contraction ``alpha exp(-(h-Y)/d0)`` on
    the L face. Curvature from a circle fitted to the midline over 0.3 < s/L < 0.7, on
    meshes with square elements ``(20 m) x m``. The observed order comes from the three
    meshes (Richardson); K0 independence is checked at ``K0_alt`` on the middle mesh.
    Linear theory applies at small alpha (band 2% for alpha <= 0.02); above that only
    mesh convergence is banded and the departure from linear theory is reported."""
    check_amplitudes(alpha, 0.0)
    geom = _strip()
    act = Constant()
    vals = []
    for m in across:
        mesh = make_beam_mesh(geom, int(20 * m), m, element)
        lam = act(geom, mesh.iso.s, mesh.iso.Y, 0.0, alpha, 0.0)
        x, _ = solve_equilibrium(mesh, _material(G, K0), lam, n_load=max(1, int(np.ceil(alpha / 0.05))))
        vals.append(_central_curvature(mesh, x) * geom.thickness / max(alpha, 1e-300))
    mesh = make_beam_mesh(geom, int(20 * across[1]), across[1], element)
    lam = act(geom, mesh.iso.s, mesh.iso.Y, 0.0, alpha, 0.0)
    x, _ = solve_equilibrium(mesh, _material(G, K0_alt), lam, n_load=max(1, int(np.ceil(alpha / 0.05))))
    k_alt = _central_curvature(mesh, x) * geom.thickness / max(alpha, 1e-300)
    d1, d2 = vals[1] - vals[0], vals[2] - vals[1]
    order = float(np.log2(abs(d1 / d2))) if d2 != 0 else float("inf")
    extrap = vals[2] + d2 / (2**order - 1) if np.isfinite(order) and order > 0 else vals[2]
    metrics = {"kappa_h_over_alpha": vals[-1], "by_mesh": vals, "observed_order": order,
               "extrapolated": extrap, "linear_theory": LINEAR_KAPPA_H_OVER_ALPHA,
               "relative_to_linear": vals[-1] / LINEAR_KAPPA_H_OVER_ALPHA - 1,
               "mesh_change": abs(d2) / vals[-1],
               "K0_sensitivity": abs(k_alt / vals[1] - 1)}
    bands = {"mesh_change": [0.0, 0.005], "K0_sensitivity": [0.0, 0.01]}
    if alpha <= 0.02:
        bands["relative_to_linear"] = [-0.02, 0.02]
    return result("active-bending", metrics, bands,
                  {"alpha": alpha, "element": element, "n_across": list(across), "L_over_h": 20,
                   "G": G, "K0": K0, "K0_alt": K0_alt, "d0_over_h": 1 / 3})


def _procrustes(a, b):
    """Max distance between point sets after the best rigid alignment of b onto a."""
    ca, cb = a - a.mean(0), b - b.mean(0)
    u, _, vt = np.linalg.svd(cb.T @ ca)
    R = (u @ vt).T
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = (u @ vt).T
    return float(np.max(np.linalg.norm(ca - cb @ R.T, axis=1)))


@case("mirror-symmetry", "Swapping alpha_L and alpha_R mirrors the equilibrium shape")
def mirror_symmetry(alpha: float = 0.15, element: str = "q1-sri", G: float = 1e3, K0: float = 1e4):
    """Seed geometry (delta = 0.4). The shape under (alpha_L, alpha_R) = (alpha, 0), reflected
    across the body axis (y -> -y, L face <-> R face), must coincide with the shape under
    (0, alpha) up to a rigid motion; the bend turns toward the contracted face."""
    geom = BeamGeometry()
    mesh = make_beam_mesh(geom, 80, 4, element)
    act = Constant()
    shapes = []
    for al, ar in ((alpha, 0.0), (0.0, alpha)):
        lam = act(geom, mesh.iso.s, mesh.iso.Y, 0.0, al, ar)
        x, _ = solve_equilibrium(mesh, _material(G, K0), lam, n_load=4)
        shapes.append(x)
    m = mesh.n_across + 1
    swap = np.arange(mesh.n_nodes).reshape(-1, m)[:, ::-1].ravel()   # L <-> R node map
    mirrored = shapes[0][swap] * np.array([1.0, -1.0])
    size = np.max(np.abs(shapes[1] - mesh.X))

    def tail_side(x):
        """+1 when the tail lies left (+y side) of the head's heading, -1 when right: the body
        curls toward the contracted face."""
        mid = mesh.midline(x)
        heading, tail = mid[0] - mid[3], mid[-1] - mid[0]
        return float(np.sign(heading[0] * tail[1] - heading[1] * tail[0]))

    metrics = {"mirror_error": _procrustes(shapes[1], mirrored) / size,
               "tail_side_L": tail_side(shapes[0]), "tail_side_R": tail_side(shapes[1])}
    bands = {"mirror_error": [0.0, 1e-8], "tail_side_L": [1, 1], "tail_side_R": [-1, -1]}
    return result("mirror-symmetry", metrics, bands,
                  {"alpha": alpha, "element": element, "G": G, "K0": K0, "delta": geom.delta})
