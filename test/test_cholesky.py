"""The kappa fit's small symmetric solves (scp_ros.control.cholesky) against LAPACK's."""
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from scp_ros.control.cholesky import solve_spd, solve_symmetric


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 6), seed=st.integers(0, 2**31 - 1), rows=st.integers(1, 3),
       spread=st.floats(-8.0, 8.0))
def test_a_positive_definite_system_is_solved_as_lapack_solves_it(n, seed, rows, spread):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    a = (q * np.logspace(0.0, spread, n)) @ q.T        # condition number up to 1e8
    a = 0.5 * (a + a.T)
    b = rng.normal(size=(rows, n))
    expected = np.linalg.solve(a, b.T).T
    factor, x = a.copy(), b.copy()
    assert solve_spd(factor, x)
    scale = np.abs(expected).max() + 1e-300
    cond = np.linalg.cond(a)
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-13 * cond * scale)
    kept, y = a.copy(), b.copy()
    solve_symmetric(kept, y)
    np.testing.assert_array_equal(kept, a)              # its matrix untouched
    np.testing.assert_array_equal(y, x)


@pytest.mark.parametrize('a', [np.diag([1.0, -2.0, 3.0]), np.array([[1.0, 2.0], [2.0, 1.0]]),
                               np.array([[np.nan, 0.0], [0.0, 1.0]])])
def test_a_matrix_that_is_not_positive_definite_is_reported(a):
    assert not solve_spd(a.copy(), np.ones((1, a.shape[0])))


def test_an_indefinite_symmetric_system_falls_back_to_lapacks_lu():
    a = np.array([[1.0, 2.0], [2.0, 1.0]])     # eigenvalues 3 and -1: no Cholesky factor
    b = np.array([[3.0, 0.0], [1.0, 1.0]])
    x = b.copy()
    solve_symmetric(a, x)
    np.testing.assert_allclose(x, np.linalg.solve(a, b.T).T, rtol=1e-15)
    with pytest.raises(np.linalg.LinAlgError):
        solve_symmetric(np.zeros((2, 2)), b.copy())
