"""Signal fields (esdi_ros.core.fields): values of eqs. (18) and (36), gradients against
finite differences, maximizers, the scalar call psi_point, and bad parameters."""
import numpy as np
import pytest

from esdi_ros.core import fields
from esdi_ros.core.errors import ParameterError

RNG = np.random.default_rng(20240613)

FIELDS = {
    'paper_eq36': fields.PaperField2D(),
    'paper_eq36 modified': fields.PaperField2D(base=5.0, ripple=-0.7, wavenumber=2.0, length=3.0),
    'polynomial eq18': fields.Polynomial1D(),
    'gaussians 2-D': fields.Gaussians((1.0, 0.6), ((0.0, 0.0), (2.0, -1.0)), (0.8, 0.5)),
    'gaussians 1-D': fields.Gaussians((1.0, 0.5), ((0.0,), (1.5,)), (0.5, 0.3)),
}


def _points(f, n=200, spread=4.0):
    return RNG.uniform(-spread, spread, (n, f.dim))


def test_eq36_values():
    f = fields.PaperField2D()
    # eq. (36) at hand-computed points: psi(0) = 8; psi(q) = (6 + cos 3q1 + cos 3q2) e^{-|q|^2/25}
    assert f.psi(np.zeros(2)) == 8.0
    q = np.array([1.0, -2.0])
    assert f.psi(q) == pytest.approx((6 + np.cos(3) + np.cos(6)) * np.exp(-5 / 25), rel=1e-15)
    assert f.psi(np.zeros((3, 4, 2))).shape == (3, 4)


def test_eq18_values_and_extrema():
    f = fields.Polynomial1D()
    th = np.linspace(-2, 2, 9)
    np.testing.assert_allclose(f.psi(th[:, None]), -th**4 + 8 / 15 * th**3 + 6 / 5 * th**2 + 10,
                               rtol=1e-15)
    # Section 3.3: global maximum at theta = +1, local maximum at theta = -0.6 (psi' has the
    # exact roots -0.6, 0, 1: psi' = -4 t (t - 1)(t + 0.6))
    np.testing.assert_allclose(f.critical_points(), [-0.6, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(f.global_maximizer(), [1.0], atol=1e-12)


@pytest.mark.parametrize('name', FIELDS)
def test_gradient_matches_central_differences(name):
    # central differences with step 1e-5: truncation ~ psi''' h^2/6 ~ 1e-10 (psi''' <= ~30
    # here) plus rounding ~ 1e-16 * psi / h ~ 1e-10; tolerance 1e-8 absolute.
    f = FIELDS[name]
    q = _points(f)
    g = f.grad(q)
    step = 1e-5
    for i in range(f.dim):
        e = np.zeros(f.dim)
        e[i] = step
        fd = (f.psi(q + e) - f.psi(q - e)) / (2 * step)
        np.testing.assert_allclose(g[:, i], fd, atol=1e-8)


@pytest.mark.parametrize('name', FIELDS)
def test_psi_point_equals_psi(name):
    # psi_point is one call of the kernel psi, psi an array map of it: the same bits
    f = FIELDS[name]
    for q in _points(f, 50):
        value = f.psi_point(tuple(q))
        assert isinstance(value, float)
        assert value == float(f.psi(q))


def test_global_maximizers():
    assert np.array_equal(fields.PaperField2D().global_maximizer(), [0.0, 0.0])
    g = fields.Gaussians((1.0, 0.6), ((0.0, 0.0), (2.0, -1.0)), (0.8, 0.5))
    x = g.global_maximizer()
    # the 0.6 source pulls the maximizer of the 1.0 source a little towards (2, -1); the
    # gradient there is zero (BFGS, gtol 1e-12) and psi is larger than at both centres
    assert np.linalg.norm(g.grad(x)) < 1e-8
    assert g.psi(x) >= max(g.psi(np.zeros(2)), g.psi(np.array([2.0, -1.0])))
    assert np.linalg.norm(x) < 0.1


def test_hessian_of_eq36_at_the_origin():
    # d^2 psi / dq_i^2 at 0 = (6 + 2)(-2/25) - 9 = -9.64, mixed 0 (central differences, 1e-6)
    h = fields.PaperField2D().hessian(np.zeros(2))
    np.testing.assert_allclose(h, [[-9.64, 0.0], [0.0, -9.64]], atol=1e-5)


@pytest.mark.parametrize('make,match', [
    (lambda: fields.PaperField2D(length=0.0), 'length must be a finite number > 0'),
    (lambda: fields.PaperField2D(base=2.0, ripple=1.0), 'base must exceed 2'),
    (lambda: fields.Polynomial1D((1.0, 0.0, 1.0)), 'negative leading coefficient'),
    (lambda: fields.Polynomial1D((1.0, 0.0, 0.0, -1.0)), 'even degree'),
    (lambda: fields.Gaussians((1.0,), ((0.0, 0.0),), (0.0,)), 'widths must be > 0'),
    (lambda: fields.Gaussians((1.0, 2.0), ((0.0, 0.0),), (1.0,)), 'same number of sources'),
    (lambda: fields.make_field('nope'), "unknown field type 'nope'"),
    (lambda: fields.make_field('paper_eq36', size=3), "field 'paper_eq36'"),
])
def test_bad_field_parameters(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_wrong_point_shape_is_an_error():
    with pytest.raises(ParameterError, match=r'points must have shape \(\.\.\., 2\)'):
        fields.PaperField2D().psi(np.zeros(3))
