"""The elementwise small-matrix products and the small solve equal ``@`` and LU."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.sim import dot, matmul, matvec, quadratic, solve_lyapunov, solve_small, vecmat

RNG = np.random.default_rng(3)


@pytest.mark.parametrize("n,k,m", [(1, 1, 1), (3, 2, 4), (6, 6, 6), (2, 20, 3)])
def test_products_equal_matmul(n, k, m):
    a = RNG.normal(size=(n, k)).astype(np.float32)
    b = RNG.normal(size=(k, m)).astype(np.float32)
    x = RNG.normal(size=k).astype(np.float32)
    y = RNG.normal(size=n).astype(np.float32)
    np.testing.assert_allclose(matmul(a, b), a @ b, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(matvec(a, x), a @ x, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(vecmat(y, a), y @ a, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(dot(x, x), x @ x, rtol=1e-5)
    s = RNG.normal(size=(k, k)).astype(np.float32)
    np.testing.assert_allclose(quadratic(x, s, x), x @ s @ x, rtol=1e-4, atol=1e-5)


def test_products_under_vmap_stay_elementwise_and_correct():
    a = RNG.normal(size=(7, 3, 3)).astype(np.float32)
    x = RNG.normal(size=(7, 3)).astype(np.float32)
    got = jax.vmap(matvec, in_axes=(0, 0))(a, x)
    np.testing.assert_allclose(got, np.einsum("bij,bj->bi", a, x), rtol=1e-5, atol=1e-6)
    hlo = jax.jit(jax.vmap(matvec)).lower(a, x).compile().as_text()
    assert " dot(" not in hlo  # no batched dot_general, hence no transposes around it


@pytest.mark.parametrize("k", [1, 2, 3, 9, 16])
def test_solve_small_equals_lu(k):
    a = RNG.normal(size=(k, k)).astype(np.float32) + 3 * np.eye(k, dtype=np.float32)
    b = RNG.normal(size=(k, 4)).astype(np.float32)
    np.testing.assert_allclose(solve_small(a, b), np.linalg.solve(a, b), rtol=1e-4, atol=1e-5)
    grad = jax.grad(lambda a: jnp.sum(solve_small(a, b)))(jnp.asarray(a))
    ref = jax.grad(lambda a: jnp.sum(jnp.linalg.solve(a, b)))(jnp.asarray(a))
    np.testing.assert_allclose(grad, ref, rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize("k", [3, 9, 16])
def test_unrolled_elimination_pivots_and_stays_out_of_lapack(k):
    # A zero diagonal (a permutation-like matrix, as a companion form's Kronecker system
    # has) defeats elimination without row exchanges: the pivoting must find the rows.
    perm = np.roll(np.eye(k, dtype=np.float32), 1, axis=0)
    a = perm * RNG.uniform(1.0, 2.0, size=(k, 1)).astype(np.float32)
    a = a + 1e-3 * RNG.normal(size=(k, k)).astype(np.float32)
    b = RNG.normal(size=(k, 2)).astype(np.float32)
    assert np.all(np.abs(np.diag(a)) < 0.01)
    np.testing.assert_allclose(solve_small(a, b), np.linalg.solve(a, b), rtol=1e-4, atol=1e-4)
    batched = jax.vmap(solve_small)(jnp.stack([a, 2 * a]), jnp.stack([b, b]))
    np.testing.assert_allclose(batched[1], np.linalg.solve(2 * a, b), rtol=1e-4, atol=1e-4)
    hlo = jax.jit(solve_small).lower(a, b).as_text()
    assert "custom_call" not in hlo  # no LAPACK call: loops around it compile whole


def test_lyapunov_of_a_companion_matrix():
    # Companion form of (s + 1)(s + 2)(s + 3): zeros on the diagonal of A.
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-6.0, -11.0, -6.0]], np.float32)
    q = np.diag([1.0, 2.0, 3.0]).astype(np.float32)
    p = np.asarray(solve_lyapunov(jnp.asarray(a), jnp.asarray(q)))
    np.testing.assert_allclose(a.T @ p + p @ a, -q, atol=1e-4)
    assert np.all(np.linalg.eigvalsh(p) > 0)  # A Hurwitz, Q > 0 => P > 0
