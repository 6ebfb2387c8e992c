"""Block-tridiagonal systems of the beam's tangent: assembly, product, exact solve.

A body mesh (:class:`~fishjax.mesh.FEMesh`) numbers its nodes station by station
(``node = station * m + j``, ``m = per_station``: along the beam, across the strip), and
every element joins two neighbouring stations, so with the dofs ordered ``(node,
component)`` any symmetric matrix assembled from element matrices is block tridiagonal:
``n = stations`` diagonal blocks ``D_i`` and upper blocks ``U_i`` (coupling station i to
i+1; the lower ones are ``U_i^T``), each ``b x b`` with ``b = 2 m``.

:func:`solve` is block cyclic reduction (Heller, SIAM J. Numer. Anal. 13, 1976; Golub &
Van Loan, *Matrix Computations*): each level eliminates the odd-numbered blocks with one
batched inversion and leaves a block-tridiagonal system of half the size, so a solve is
``ceil(log2 n)`` levels of batched small-matrix work, exact (no iteration count, no
tolerance), differentiable, vmappable, and with no sequential sweep along the body that
would serialise on an accelerator. The blocks are inverted by Gauss-Jordan elimination
without pivoting, which is stable for the symmetric positive definite systems of the
implicit solid update (their Schur complements stay positive definite). Measured on the
h = 0.05 swimmer at h_E = 1/64 (81 blocks of 10 x 10, one core): the 40 block inverses of a level take
15 us by this elimination against 134 us with LAPACK's batched solves, and a whole solve
0.13 ms against 0.35 ms for a sequential block Thomas sweep by ``lax.scan``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .mesh import FEMesh


@dataclass(frozen=True, eq=False)
class BlockPattern:
    """Where each entry of the element matrices goes (numpy, static).

    The elements are grouped by the first station they touch, ``per`` to a station in the
    same local arrangement (a structured mesh): `order` (Ne,) lists them station by
    station, and `slot` (per, 2 nen, 2 nen) gives each entry of such a group its place in
    three blocks per station, ``(D_i, D_{i+1}, U_i)`` flattened, or ``3 b^2`` (dropped)
    for entries below the block diagonal (the transposes of entries of ``U_i``).
    `n`, `b`: number of blocks and block size.
    """

    n: int
    b: int
    per: int
    order: np.ndarray
    slot: np.ndarray


def element_dofs(mesh: FEMesh) -> np.ndarray:
    """Each element's dof numbers ``2 node + component``, (Ne, 2 nen), in the local order
    ``(node a, component i)`` of :func:`fishjax.material.element_tangents`."""
    conn = mesh.iso.conn
    return (2 * conn[:, :, None] + np.arange(2)).reshape(conn.shape[0], -1)


def station_pattern(mesh: FEMesh) -> BlockPattern:
    """The block layout of ``mesh``'s dofs; raises ``ValueError`` for a mesh whose
    elements do not repeat station by station, or join stations more than one apart."""
    m = mesh.per_station
    n, b = mesh.stations, 2 * m
    conn = mesh.iso.conn
    dof = element_dofs(mesh)
    station = dof // b
    first = station.min(axis=1)
    order = np.argsort(first, kind="stable")
    per = conn.shape[0] // (n - 1)
    rel = (station - first[:, None])[order].reshape(n - 1, per, -1)
    local = (dof % b)[order].reshape(n - 1, per, -1)
    if per * (n - 1) != conn.shape[0] or np.any(rel != rel[:1]) or np.any(local != local[:1]) \
            or np.any(rel > 1):
        raise ValueError("mesh: the elements do not repeat station by station between "
                         "neighbouring stations; the tangent is not block tridiagonal")
    si, sj = rel[0][:, :, None], rel[0][:, None, :]
    li, lj = local[0][:, :, None], local[0][:, None, :]
    kind = np.where(si == sj, si, np.where(sj > si, 2, 3))        # D_i, D_i+1, U_i, dropped
    slot = np.where(kind < 3, kind * b * b + li * b + lj, 3 * b * b)
    return BlockPattern(n=n, b=b, per=per, order=order, slot=slot.astype(np.int32))


def assemble(pattern: BlockPattern, Ke, diag=None, nodes=None):
    """Blocks ``(D (n, b, b), U (n-1, b, b))`` of ``sum_e K_e (+ diag(diag))`` from element
    matrices `Ke` (Ne, 2 nen, 2 nen); `diag`: (n b,) dof-wise diagonal to add, or None;
    `nodes`: (n b / 2, 2, 2) node-wise 2 x 2 blocks to add, or None.

    One scatter-add of ``per (2 nen)^2`` rows, each the entries of one slot at every
    station."""
    n, b = pattern.n, pattern.b
    vals = jnp.moveaxis(Ke[pattern.order].reshape(n - 1, -1), 0, -1)       # (per 4nen^2, n-1)
    z = jnp.zeros((3 * b * b + 1, n - 1), Ke.dtype).at[pattern.slot.ravel()].add(vals)
    z = jnp.moveaxis(z[:-1].reshape(3, b, b, n - 1), -1, 1)                # (3, n-1, b, b)
    zero = jnp.zeros((1, b, b), Ke.dtype)
    D = jnp.concatenate([z[0], zero]) + jnp.concatenate([zero, z[1]])
    if diag is not None:
        D = D + diag.reshape(n, b)[:, :, None] * jnp.eye(b, dtype=Ke.dtype)
    if nodes is not None:
        per = b // 2
        eye = jnp.eye(per, dtype=Ke.dtype)
        D = D + jnp.einsum("npij,pq->npiqj", nodes.reshape(n, per, 2, 2), eye).reshape(n, b, b)
    return D, z[2]


def matvec(D, U, x):
    """``A x`` for the block-tridiagonal ``A`` and ``x`` (n, b)."""
    y = jnp.einsum("nij,nj->ni", D, x)
    y = y.at[:-1].add(jnp.einsum("nij,nj->ni", U, x[1:]))
    return y.at[1:].add(jnp.einsum("nji,nj->ni", U, x[:-1]))


#: Blocks larger than this are inverted by LAPACK's batched inverse (partial pivoting).
#: The bound was set when the elimination was unrolled and slower above it; as a loop it
#: is about as fast (float64, one core, b = 40, 10 blocks: a factorisation and solve in
#: 0.59 ms against LAPACK's 0.70 ms), and the bound stays so that large blocks keep
#: LAPACK's pivoting. The beam's blocks (10 at h_E = 1/64, 18 at 1/128) stay below it;
#: the slab's strip (2 n_x, 80 at 64 cells) goes above.
GJ_MAX_BLOCK = 24
#: Batches of at least this many blocks are eliminated with the batch axis last (vector
#: work along the batch): a level of 120 blocks of 14 inverts in 0.05 ms against 0.17 ms
#: with the batch first, while below about 30 blocks the batch-first loop is as fast or
#: faster (float32, one core, 2026-12-24).
GJ_BATCH_LAST = 32


def _inverse(A):
    """Batched inverse (..., b, b) by Gauss-Jordan elimination without pivoting (for
    symmetric positive definite blocks), in place: step k is the rank-one update
    ``A -= (A[:, k] - e_k) (A[k, :] + e_k)^T / A[k, k]``, which leaves the pivot row
    divided by the pivot, the pivot column ``-A[:, k] / p`` and the pivot ``1/p``; blocks
    above :data:`GJ_MAX_BLOCK` go to ``jnp.linalg.inv``. The b steps are one loop, not
    unrolled: a program that does not grow with b, at the same run time (a factorisation
    and solve of 161 blocks of 18 in float32 compiles in 5-6 s against 16-20 s unrolled;
    benchmarks/compile_time.py). A batch of at least :data:`GJ_BATCH_LAST` blocks is
    eliminated with the batch axis last, so that each rank-one update runs along it."""
    b = A.shape[-1]
    if b > GJ_MAX_BLOCK:
        return jnp.linalg.inv(A)
    batch_last = A.ndim == 3 and A.shape[0] >= GJ_BATCH_LAST
    M = jnp.moveaxis(A, 0, -1) if batch_last else A
    row_axis, col_axis = (0, 1) if batch_last else (-2, -1)     # M's rows, columns
    entry_axis = 0 if batch_last else -1                          # a row's entries
    index = jnp.arange(b).reshape((b, 1) if batch_last else (b,))

    def eliminate(k, M):
        e = (index == k).astype(M.dtype)
        pivot_row = jax.lax.dynamic_index_in_dim(M, k, row_axis, keepdims=False)
        col = jax.lax.dynamic_index_in_dim(M, k, col_axis, keepdims=False) - e
        row = (pivot_row + e) / jax.lax.dynamic_index_in_dim(pivot_row, k, entry_axis)
        return M - jnp.expand_dims(col, col_axis) * jnp.expand_dims(row, row_axis)

    M = jax.lax.fori_loop(0, b, eliminate, M)
    return jnp.moveaxis(M, -1, 0) if batch_last else M


def factor(D, U) -> list:
    """Block cyclic reduction of the symmetric block-tridiagonal ``A`` (:func:`assemble`):
    the per-level arrays that :func:`apply` needs, so one factorisation serves several
    right-hand sides. A list of ``(inv, a_low, a_up, u_eo, l_eo)`` per level, ending with
    the inverse of the last single block. The default swimmer's 241 blocks of 14 (h_E =
    1/192) factorise in 0.59 ms in float32 on one core, 1.05 ms before the first levels
    were eliminated batch-last and each level's five products became three (2026-12-24)."""
    levels, b = [], D.shape[-1]
    while D.shape[0] > 1:
        n = D.shape[0]
        # odd block 2k+1 couples to even k (lower, U[2k]^T) and even k+1 (upper, U[2k+1])
        no, ne = n // 2, (n + 1) // 2
        up_odd = U[1::2]                                  # odd k -> even k+1 (ne - 1 of them)
        pad = no - up_odd.shape[0]                        # 1 when n is even: the last is odd
        up_full = jnp.concatenate([up_odd, jnp.zeros((pad,) + up_odd.shape[1:], D.dtype)])
        inv = _inverse(D[1::2])
        u_eo = U[0::2][:no]                               # even k -> odd k
        # D_o^-1 [L_o | U_o] in one product, then u_eo times both: fewer, wider products
        a = inv @ jnp.concatenate([jnp.swapaxes(u_eo, -1, -2), up_full], -1)
        a_low, a_up = a[..., :b], a[..., b:]
        l_eo = jnp.swapaxes(up_odd, -1, -2)               # even k+1 -> odd k
        nl = up_odd.shape[0]
        s = u_eo @ a                                      # [u_eo a_low | u_eo a_up]
        D = D[0::2].at[:no].add(-s[..., :b]).at[1:1 + nl].add(-l_eo @ a_up[:nl])
        U = -s[:ne - 1, :, b:]                            # even k -> even k+1
        levels.append((inv, a_low, a_up, u_eo, l_eo))
    levels.append(_inverse(D[0]))
    return levels


def apply(levels: list, r):
    """``A^-1 r`` for ``r`` (n, b) from :func:`factor`'s levels."""
    mv = lambda m, v: jnp.einsum("kij,kj->ki", m, v)
    rs = []
    for inv, _, _, u_eo, l_eo in levels[:-1]:
        no, nl = inv.shape[0], l_eo.shape[0]
        a_r = mv(inv, r[1::2])                            # D_o^-1 r_o
        rs.append(a_r)
        r = r[0::2].at[:no].add(-mv(u_eo, a_r)).at[1:1 + nl].add(-mv(l_eo, a_r[:nl]))
    x = (levels[-1] @ r[0])[None]
    for (inv, a_low, a_up, _, _), a_r in zip(reversed(levels[:-1]), reversed(rs)):
        no, ne = inv.shape[0], x.shape[0]
        x_next = jnp.concatenate([x[1:], jnp.zeros((no - ne + 1,) + x.shape[1:], x.dtype)])[:no]
        xo = a_r - mv(a_low, x[:no]) - mv(a_up, x_next)
        x = jnp.zeros((ne + no,) + x.shape[1:], x.dtype).at[0::2].set(x).at[1::2].set(xo)
    return x


def solve(D, U, r, levels: list | None = None):
    """Solve ``A x = r`` for the symmetric block-tridiagonal ``A`` (:func:`assemble`) and
    ``r`` (n, b) by block cyclic reduction; returns x (n, b). `levels`: ``factor(D, U)``
    when it is at hand (computed here otherwise).

    Differentiated implicitly (``jax.lax.custom_linear_solve``): a tangent or cotangent
    costs one more :func:`apply` of the same factorisation and a product with the blocks'
    derivative, ``dx = A^-1 (dr - dA x)``, instead of the derivative of every elimination
    step; no derivative flows through `levels` themselves."""
    levels = factor(D, U) if levels is None else levels
    return jax.lax.custom_linear_solve(lambda x: matvec(D, U, x), r,
                                       lambda _, b: apply(levels, b), symmetric=True)
