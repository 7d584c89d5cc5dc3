"""Small dense linear-algebra helpers that stay inside JAX (differentiable).

The products (:func:`dot`, :func:`matvec`, :func:`vecmat`, :func:`matmul`,
:func:`quadratic`) are for the tiny matrices inside a controller. Under ``jax.vmap`` over a
batch, ``a @ x`` becomes a *batched* ``dot_general``: XLA's CPU backend then transposes
the batch to put the case axis first, calls a matrix-multiply kernel for a 3x3 problem per
case, and transposes back; each is a separate kernel that cannot fuse with the
elementwise code around it. Written as an explicit sum of products over the (static)
contracted dimension, the same product stays elementwise over the batch and fuses into the
neighbouring loop, which is what a batch of thousands of cases wants
(``benchmarks/bench_vector_field.py``).

The functions take the shapes of ``@`` and return what ``@`` returns, to float rounding
(the sums run in index order).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

_UNROLL = 16  # contracted dimensions up to this size are unrolled into a sum of products


def ordered_sum(terms) -> Array:
    """``terms[0] + terms[1] + ...`` added in index order (the order fixes the rounding,
    whatever the batch width)."""
    total = terms[0]
    for term in terms[1:]:
        total = total + term
    return total


def dot(x: Float[Array, " k"], y: Float[Array, " k"]) -> Float[Array, ""]:
    """``x @ y`` for two vectors."""
    k = x.shape[-1]
    if k > _UNROLL:
        return jnp.sum(x * y, axis=-1)
    return ordered_sum([x[..., i] * y[..., i] for i in range(k)])


def matvec(a: Float[Array, "n k"], x: Float[Array, " k"]) -> Float[Array, " n"]:
    """``a @ x``."""
    k = a.shape[-1]
    if k > _UNROLL:
        return jnp.sum(a * x[..., None, :], axis=-1)
    return ordered_sum([a[..., :, i] * x[..., i, None] for i in range(k)])


def vecmat(x: Float[Array, " k"], a: Float[Array, "k m"]) -> Float[Array, " m"]:
    """``x @ a``."""
    k = a.shape[-2]
    if k > _UNROLL:
        return jnp.sum(x[..., :, None] * a, axis=-2)
    return ordered_sum([x[..., i, None] * a[..., i, :] for i in range(k)])


def matmul(a: Float[Array, "n k"], b: Float[Array, "k m"]) -> Float[Array, "n m"]:
    """``a @ b``."""
    k = a.shape[-1]
    if k > _UNROLL:
        return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)
    return ordered_sum([a[..., :, i, None] * b[..., i, None, :] for i in range(k)])


def quadratic(
    x: Float[Array, " n"], a: Float[Array, "n n"], y: Float[Array, " n"]
) -> Float[Array, ""]:
    """``x @ a @ y``."""
    return dot(vecmat(x, a), y)


def solve_small(a: Float[Array, "k k"], b: Float[Array, "k m"]) -> Float[Array, "k m"]:
    """``a^-1 b`` for a small square ``a``: closed form (Cramer) for ``k <= 2``, Gaussian
    elimination with partial pivoting unrolled into elementwise operations for
    ``k <= 16``, else ``jnp.linalg.solve``.

    Per case inside a batch, a 2x2 innovation covariance is then a few elementwise
    operations rather than a batched LU factorisation call. Unrolled, a solve also stays
    out of LAPACK: a LAPACK call inside a loop (the 9x9 Kronecker system of a Lyapunov
    equation solved at every vector-field evaluation) is a library call XLA's CPU backend
    cannot compile into the loop, so the whole loop runs kernel by kernel.
    """
    k = a.shape[-1]
    if k == 1:
        return b / a[..., 0:1, 0:1]
    if k == 2:
        det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
        row0 = (a[..., 1, 1, None] * b[..., 0, :] - a[..., 0, 1, None] * b[..., 1, :]) / det[
            ..., None
        ]
        row1 = (a[..., 0, 0, None] * b[..., 1, :] - a[..., 1, 0, None] * b[..., 0, :]) / det[
            ..., None
        ]
        return jnp.stack([row0, row1], axis=-2)
    if k <= _UNROLL:
        return _solve_unrolled(a, b)
    return jnp.linalg.solve(a, b)


@jax.custom_jvp
def _solve_unrolled(a, b):
    return _eliminate(a, b)


@_solve_unrolled.defjvp
def _solve_unrolled_jvp(primals, tangents):
    """``dx = A^-1 (db - dA x)``, with the factors of ``A`` computed once and applied to
    ``b`` and to the tangent: the derivative costs two triangular sweeps per tangent,
    not the derivative of every elimination step (and the tangent map is linear in
    ``(dA, db)``, so reverse mode transposes it as it stands)."""
    a, b = primals
    da, db = tangents
    factors = _factor(a)
    x = _apply(factors, b)
    return x, _apply(factors, db - matmul(da, x))


def _eliminate(a, b):
    """Gaussian elimination with partial pivoting over the static size ``k``: row swaps
    are selects on the pivot's index, so it is elementwise code, batched or not."""
    k = a.shape[-1]
    rows = [jnp.concatenate([a[..., i, :], b[..., i, :]], axis=-1) for i in range(k)]
    for c in range(k):
        below = rows[c:]
        size = jnp.stack([jnp.abs(r[..., c]) for r in below], axis=-1)
        choice = jnp.argmax(size, axis=-1)[..., None]
        pivot = below[0]
        for j, r in enumerate(below[1:], start=1):
            pivot = jnp.where(choice == j, r, pivot)
        # The pivot row moves to c; row c takes the pivot row's place.
        swapped = [jnp.where(choice == j, rows[c], r) for j, r in enumerate(below[1:], start=1)]
        rows[c] = pivot
        for j, r in enumerate(swapped, start=c + 1):
            rows[j] = r - (r[..., c, None] / pivot[..., c, None]) * pivot
    x = [None] * k
    for i in reversed(range(k)):
        rhs = rows[i][..., k:]
        for j in range(i + 1, k):
            rhs = rhs - rows[i][..., j, None] * x[j]
        x[i] = rhs / rows[i][..., i, None]
    return jnp.stack(x, axis=-2)


def _factor(a):
    """The elimination of :func:`_eliminate` on ``a`` alone: per column the pivot's index
    and the multipliers, and the upper-triangular rows left."""
    k = a.shape[-1]
    rows = [a[..., i, :] for i in range(k)]
    steps = []
    for c in range(k):
        below = rows[c:]
        size = jnp.stack([jnp.abs(r[..., c]) for r in below], axis=-1)
        choice = jnp.argmax(size, axis=-1)[..., None]
        pivot, swapped = _swap(rows, c, choice)
        rows[c] = pivot
        multipliers = []
        for j, r in enumerate(swapped, start=c + 1):
            m = r[..., c, None] / pivot[..., c, None]
            multipliers.append(m)
            rows[j] = r - m * pivot
        steps.append((choice, multipliers))
    return steps, rows


def _swap(rows, c, choice):
    """``(the pivot row, the rows below c with row c in the pivot row's place)``."""
    below = rows[c:]
    pivot = below[0]
    for j, r in enumerate(below[1:], start=1):
        pivot = jnp.where(choice == j, r, pivot)
    swapped = [jnp.where(choice == j, rows[c], r) for j, r in enumerate(below[1:], start=1)]
    return pivot, swapped


def _apply(factors, b):
    """``A^-1 b`` from :func:`_factor`'s factors of ``A`` (linear in ``b``)."""
    steps, upper = factors
    k = len(upper)
    rows = [b[..., i, :] for i in range(k)]
    for c, (choice, multipliers) in enumerate(steps):
        pivot, swapped = _swap(rows, c, choice)
        rows[c] = pivot
        for j, (r, m) in enumerate(zip(swapped, multipliers, strict=True), start=c + 1):
            rows[j] = r - m * pivot
    x = [None] * k
    for i in reversed(range(k)):
        rhs = rows[i]
        for j in range(i + 1, k):
            rhs = rhs - upper[i][..., j, None] * x[j]
        x[i] = rhs / upper[i][..., i, None]
    return jnp.stack(x, axis=-2)


def solve_lyapunov(a: Float[Array, "n n"], q: Float[Array, "n n"]) -> Float[Array, "n n"]:
    """Solve the continuous Lyapunov equation ``A^T P + P A = -Q`` for ``P`` (eq. 2.21).

    Uses the Kronecker form ``(I (x) A^T + A^T (x) I) vec(P) = -vec(Q)``, exact and
    differentiable; meant for the small matrices of reference models (n <= ~10; the
    ``n^2`` system is solved by :func:`solve_small`, unrolled up to n = 4).
    The result is symmetrised to remove round-off asymmetry.
    """
    n = a.shape[0]
    eye = jnp.eye(n, dtype=a.dtype)
    lhs = jnp.kron(eye, a.T) + jnp.kron(a.T, eye)
    p = solve_small(lhs, -q.reshape(-1, 1)).reshape(n, n)
    return 0.5 * (p + p.T)


def is_hurwitz(a) -> bool:
    """``True`` if every eigenvalue of ``a`` has a strictly negative real part (NumPy)."""
    import numpy as np

    return bool(np.all(np.real(np.linalg.eigvals(np.asarray(a, dtype=float))) < 0))
