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

import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = [
    "solve_lyapunov",
    "is_hurwitz",
    "dot",
    "matvec",
    "vecmat",
    "matmul",
    "quadratic",
    "solve_small",
]
_UNROLL = 16  # contracted dimensions up to this size are unrolled into a sum of products


def _contract(terms) -> Array:
    total = terms[0]
    for term in terms[1:]:
        total = total + term
    return total


def dot(x: Float[Array, " k"], y: Float[Array, " k"]) -> Float[Array, ""]:
    """``x @ y`` for two vectors."""
    k = x.shape[-1]
    if k > _UNROLL:
        return jnp.sum(x * y, axis=-1)
    return _contract([x[..., i] * y[..., i] for i in range(k)])


def matvec(a: Float[Array, "n k"], x: Float[Array, " k"]) -> Float[Array, " n"]:
    """``a @ x``."""
    k = a.shape[-1]
    if k > _UNROLL:
        return jnp.sum(a * x[..., None, :], axis=-1)
    return _contract([a[..., :, i] * x[..., i, None] for i in range(k)])


def vecmat(x: Float[Array, " k"], a: Float[Array, "k m"]) -> Float[Array, " m"]:
    """``x @ a``."""
    k = a.shape[-2]
    if k > _UNROLL:
        return jnp.sum(x[..., :, None] * a, axis=-2)
    return _contract([x[..., i, None] * a[..., i, :] for i in range(k)])


def matmul(a: Float[Array, "n k"], b: Float[Array, "k m"]) -> Float[Array, "n m"]:
    """``a @ b``."""
    k = a.shape[-1]
    if k > _UNROLL:
        return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)
    return _contract([a[..., :, i, None] * b[..., i, None, :] for i in range(k)])


def quadratic(
    x: Float[Array, " n"], a: Float[Array, "n n"], y: Float[Array, " n"]
) -> Float[Array, ""]:
    """``x @ a @ y``."""
    return dot(vecmat(x, a), y)


def solve_small(a: Float[Array, "k k"], b: Float[Array, "k m"]) -> Float[Array, "k m"]:
    """``a^-1 b`` for a small square ``a``: closed form (Cramer) for ``k <= 2``, else
    ``jnp.linalg.solve``. Per case inside a batch, a 2x2 innovation covariance is then a few
    elementwise operations rather than a batched LU factorisation call."""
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
    return jnp.linalg.solve(a, b)


def solve_lyapunov(a: Float[Array, "n n"], q: Float[Array, "n n"]) -> Float[Array, "n n"]:
    """Solve the continuous Lyapunov equation ``A^T P + P A = -Q`` for ``P`` (eq. 2.21).

    Uses the Kronecker form ``(I (x) A^T + A^T (x) I) vec(P) = -vec(Q)``, exact and
    differentiable; meant for the small matrices of reference models (n <= ~10).
    The result is symmetrised to remove round-off asymmetry.
    """
    n = a.shape[0]
    eye = jnp.eye(n, dtype=a.dtype)
    lhs = jnp.kron(eye, a.T) + jnp.kron(a.T, eye)
    p = jnp.linalg.solve(lhs, -q.reshape(-1)).reshape(n, n)
    return 0.5 * (p + p.T)


def is_hurwitz(a) -> bool:
    """``True`` if every eigenvalue of ``a`` has a strictly negative real part (NumPy)."""
    import numpy as np

    return bool(np.all(np.real(np.linalg.eigvals(np.asarray(a, dtype=float))) < 0))
