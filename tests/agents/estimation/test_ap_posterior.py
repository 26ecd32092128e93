"""The AP posterior against direct Gaussian evaluation and brute-force integration; cooperative
calibration against pooling the raw samples; the 95 % ellipse's coverage on data from the model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from agents.estimation.ap_posterior import (
    BASE_PRIOR,
    SINGLE_REL_ERR,
    CellNoise,
    DenseNoise,
    DistanceRows,
    Gaussian2,
    PriorBox,
    _candidates,
    _stats,
    _weights_given_c,
    ap_posterior,
    arena_prior,
    log_distance,
    mixture,
)
from agents.estimation.channel import fused_prior
from agents.estimation.gp import log_marginal_likelihood
from agents.estimation.kernels import kernel, sqdist
from agents.estimation.relative import CHI2_95_2D
from swarm.errors import EstimationError

D0, ETA = -20.0, 3.0


def _path(n: int, rng: np.random.Generator, span: float = 0.5) -> np.ndarray:
    return rng.uniform(-span, span, (n, 2))


def _rssi(X: np.ndarray, c: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    return D0 + ETA * log_distance(c[None], X)[0] + rng.normal(0, std, len(X))


def test_marginal_likelihood_matches_direct_gaussian() -> None:
    """GPML Eq. 2.43 through the 2x2 Woodbury form equals N(y; H b, K + H B H^T)."""
    rng = np.random.default_rng(0)
    X = _path(12, rng)
    y = _rssi(X, np.array([1.0, 0.5]), 2.0, rng)
    K = kernel("rbf", X, X, 3.0, 0.3) + 2.0 * np.eye(len(y))
    noise = DenseNoise(K)
    prior = Gaussian2(np.array([-25.0, 2.8]), np.array([[40.0, 1.0], [1.0, 0.2]]))
    C = np.array([[1.0, 0.5], [-0.7, 1.2], [0.1, -0.9]])
    st = _stats(noise, y)
    logp, b_mean, b_cov = _weights_given_c(_candidates(C, log_distance(C, X), noise, st, False), st, prior)
    for k, c in enumerate(C):
        H = np.column_stack([np.ones(len(y)), log_distance(c[None], X)[0]])
        direct = multivariate_normal(H @ prior.mean, K + 1e-9 * np.eye(len(y)) + H @ prior.cov @ H.T).logpdf(y)
        assert logp[k] == pytest.approx(direct, abs=1e-6)
        # weights posterior: the Bayesian linear regression formulas
        Ki = np.linalg.inv(K)
        A = np.linalg.inv(prior.cov) + H.T @ Ki @ H
        np.testing.assert_allclose(b_cov[k], np.linalg.inv(A), rtol=1e-6)
        np.testing.assert_allclose(b_mean[k], np.linalg.solve(A, np.linalg.solve(prior.cov, prior.mean)
                                                              + H.T @ Ki @ y), rtol=1e-6)


def test_posterior_matches_brute_force_integration() -> None:
    """Mean and covariance of the hierarchical grids equal a fine single grid over the whole box."""
    rng = np.random.default_rng(3)
    X = _path(25, rng)
    truth = np.array([1.1, -0.6])
    y = _rssi(X, truth, 2.0, rng)
    noise = DenseNoise(4.0 * np.eye(len(y)))
    box = PriorBox(np.zeros(2), np.array([2.0, 1.5]))
    post = ap_posterior(X, y, noise, box, grid=30, levels=4, model_choice=False)
    xs = np.linspace(-2.0, 2.0, 801)
    ys = np.linspace(-1.5, 1.5, 601)
    gx, gy = np.meshgrid(xs, ys)
    C = np.column_stack([gx.ravel(), gy.ravel()])
    st = _stats(noise, y)
    logp, _, _ = _weights_given_c(_candidates(C, log_distance(C, X), noise, st, False), st, BASE_PRIOR)
    w = np.exp(logp - logp.max())
    w /= w.sum()
    mean = w @ C
    cov = ((C - mean).T * w) @ (C - mean)
    np.testing.assert_allclose(post.mean, mean, atol=0.01)
    # the covariance has the brute-force one's shape, scaled until its 95 % ellipse holds 95 % of
    # the posterior mass (a posterior cut by the box is no Gaussian)
    s = np.trace(post.cov) / np.trace(cov)
    np.testing.assert_allclose(post.cov, s * cov, atol=0.02 * s * np.abs(cov).max() + 1e-4)
    d = C - post.mean
    m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(post.cov), d)
    assert w[m2 <= 5.991].sum() == pytest.approx(0.95, abs=0.01)


def test_trapezoid_prior_is_the_convolution_of_the_ap_and_start_boxes() -> None:
    """The arena prior (AP uniform in +/- half, start uniform in +/- start_half) against sampling
    ``a - s``, rotated; its moments and its normalisation."""
    box = PriorBox(np.array([0.3, -0.2]), np.array([1.5, 1.0]), 0.4, np.array([0.5, 0.8]))
    rng = np.random.default_rng(5)
    a = rng.uniform(-1, 1, (400_000, 2)) * box.half
    st = rng.uniform(-1, 1, (400_000, 2)) * box.start_half
    c, s = np.cos(box.heading), np.sin(box.heading)
    local = a - st
    D = box.center + np.column_stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]])
    center, half = box.bounds()
    xs = np.linspace(center[0] - half[0], center[0] + half[0], 241)
    ys = np.linspace(center[1] - half[1], center[1] + half[1], 241)
    gx, gy = np.meshgrid(xs, ys)
    G = np.column_stack([gx.ravel(), gy.ravel()])
    dens = np.exp(box.log_density(G))
    assert dens.sum() * (xs[1] - xs[0]) * (ys[1] - ys[0]) == pytest.approx(1.0, abs=0.02)
    bx, by = xs[::10], ys[::10]  # 24 x 24 bins of about 700 draws each
    hist, _, _ = np.histogram2d(D[:, 1], D[:, 0], bins=[by, bx], density=True)
    mx, my = np.meshgrid(0.5 * (bx[:-1] + bx[1:]), 0.5 * (by[:-1] + by[1:]))
    mid = np.exp(box.log_density(np.column_stack([mx.ravel(), my.ravel()])))
    assert np.abs(hist.ravel() - mid).max() < 0.15 * mid.max()
    m = box.moments()
    np.testing.assert_allclose(m.mean, D.mean(0), atol=0.01)
    np.testing.assert_allclose(m.cov, np.cov(D.T), atol=0.01)


def test_arena_prior_holds_every_possible_ap() -> None:
    """Random arenas, starts, headings and paths inside the arena: the true AP offset always has
    positive prior density, and a point path gives the arena's size around the start (and the margin)."""
    rng = np.random.default_rng(9)
    for _ in range(200):
        W = rng.uniform(1.0, 10.0, 2)
        start, ap = rng.uniform(0, 1, 2) * W, rng.uniform(0, 1, 2) * W
        path_w = start + rng.uniform(-1, 1, (30, 2)) * W * rng.uniform(0, 1)
        path_w = np.clip(path_w, 0.0, W)
        heading = rng.uniform(-np.pi, np.pi)  # own frame = common frame rotated by heading
        c, s = np.cos(heading), np.sin(heading)
        to_own = np.array([[c, s], [-s, c]])
        box = arena_prior(W, heading, (path_w - start) @ to_own.T)
        assert np.isfinite(box.log_density((to_own @ (ap - start))[None, :]))[0]
    still = arena_prior(np.array([3.2, 2.0]), 0.0, np.zeros((1, 2)))
    np.testing.assert_allclose(still.bounds()[1], [3.2 * 1.05, 2.0 * 1.05])  # the AP margin


def test_cell_noise_equals_dense() -> None:
    rng = np.random.default_rng(1)
    cells = rng.integers(0, 7, 30)
    K = 1.5 * np.eye(30) + 2.5 * (cells[:, None] == cells[None, :])
    dense, cell = DenseNoise(K), CellNoise(cells, 1.5, 2.5)
    v = rng.normal(size=30)
    G = rng.normal(size=(4, 30))
    np.testing.assert_allclose(cell.solve(v), dense.solve(v), rtol=1e-6)
    np.testing.assert_allclose(cell.quad_rows(G), dense.quad_rows(G), rtol=1e-6)
    assert cell.logdet == pytest.approx(dense.logdet, abs=1e-6)


def test_dense_quad_rows_equal_the_explicit_inverse() -> None:
    """``|L^-1 g|^2`` by the triangular product equals ``g^T K^-1 g`` with K^-1 formed."""
    rng = np.random.default_rng(2)
    X = _path(40, rng)
    K = kernel("rbf", X, X, 9.0, 0.4) + kernel("matern12", X, X, 25.0, 1.5) + 4.0 * np.eye(40)
    G = log_distance(rng.uniform(-2.0, 2.0, (50, 2)), X)
    Ki = np.linalg.inv(K + 1e-9 * np.eye(40))
    np.testing.assert_allclose(DenseNoise(K).quad_rows(G), np.einsum("ij,jk,ik->i", G, Ki, G), rtol=1e-9)


@pytest.mark.parametrize(("n", "std"), [(8, 8.0), (60, 2.0), (200, 1.0)])
def test_levels_stop_where_the_window_stops_shrinking(n: int, std: float) -> None:
    """Stopping once the next window would be >= REFINE_MIN_SHRINK of this one leaves the
    posterior's moments where refining every level puts them (to a few hundredths of its std);
    a posterior as wide as the box stops after the first level."""
    rng = np.random.default_rng(n)
    X = _path(n, rng)
    y = _rssi(X, np.array([1.2, -0.4]), std, rng)
    box = PriorBox(np.zeros(2), np.array([3.0, 2.0]))
    early = ap_posterior(X, y, DenseNoise(std**2 * np.eye(n)), box)
    every = ap_posterior(X, y, DenseNoise(std**2 * np.eye(n)), box, min_shrink=np.inf)
    assert len(every.levels) == 4
    sd = np.sqrt(np.linalg.eigvalsh(every.cov)[0])
    assert np.linalg.norm(early.mean - every.mean) <= 0.05 * sd
    np.testing.assert_allclose(early.cov, every.cov, rtol=0.05, atol=0.002 * sd**2)
    if n == 8:
        assert len(early.levels) == 1


def test_basis_marginal_likelihood_gradient() -> None:
    """The LML with a marginalised basis (``extra = H B H^T``) and per-sample noise scales:
    analytic vs finite differences."""
    rng = np.random.default_rng(2)
    X = _path(20, rng)
    H = np.column_stack([np.ones(20), log_distance(np.array([[1.0, 1.0]]), X)[0]])
    extra = H @ BASE_PRIOR.cov @ H.T
    r = rng.normal(0, 2, 20)
    scale = 1.0 / rng.integers(1, 4, 20)  # merged samples: noise variance / weight
    theta = np.log([3.0, 0.2, 1.5])
    _, g = log_marginal_likelihood("rbf", sqdist(X, X), r, theta, extra=extra, noise_scale=scale)
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-5
        fd = (log_marginal_likelihood("rbf", sqdist(X, X), r, theta + e, False, extra, scale)[0]
              - log_marginal_likelihood("rbf", sqdist(X, X), r, theta - e, False, extra, scale)[0]) / 2e-5
        assert g[j] == pytest.approx(fd, rel=1e-4, abs=1e-6)


def test_fused_calibration_equals_pooling() -> None:
    """Three robots, one frame, a known AP: base prior x peers' evidence x own samples = all pooled."""
    rng = np.random.default_rng(4)
    c = np.array([1.5, 0.4])
    box = PriorBox(c, np.array([1e-4, 1e-4]))  # the AP is known: the weights are the only unknowns
    parts = []
    for _ in range(3):
        X = _path(40, rng)
        parts.append((X, _rssi(X, c, 2.0, rng)))

    def post(X: np.ndarray, y: np.ndarray, prior: Gaussian2 = BASE_PRIOR):
        return ap_posterior(X, y, DenseNoise(4.0 * np.eye(len(y))), box, prior, grid=5, levels=1,
                            model_choice=False)

    own = [post(X, y).own_beta for X, y in parts]
    fused = post(*parts[0], fused_prior(own[1:], offset_std=0.0)).beta
    pooled = post(np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts])).beta
    np.testing.assert_allclose(fused.mean, pooled.mean, rtol=1e-4)
    np.testing.assert_allclose(fused.cov, pooled.cov, rtol=1e-3)
    # a radio offset prior only widens d0
    wide = fused_prior(own[1:], offset_std=2.0)
    assert wide.cov[0, 0] > fused_prior(own[1:], offset_std=0.0).cov[0, 0]


def test_ellipse_coverage_on_model_data() -> None:
    """Data drawn from the model itself: the 95 % ellipse holds the AP in about 95 % of trials."""
    rng = np.random.default_rng(5)
    box = PriorBox(np.zeros(2), np.array([3.0, 2.0]))
    hits = []
    for _ in range(120):
        c = rng.uniform([-3, -2], [3, 2])
        X = _path(60, rng, span=0.6)
        y = _rssi(X, c, 2.0, rng)
        p = ap_posterior(X, y, DenseNoise(4.0 * np.eye(len(y))), box, grid=30, levels=4,
                         model_choice=False)
        e = p.mean - c
        hits.append(e @ np.linalg.solve(p.cov, e) <= CHI2_95_2D)
    assert 0.88 <= np.mean(hits) <= 0.995


def test_wide_posterior_when_data_cannot_pin_the_source() -> None:
    """Pure noise (no path loss): the posterior stays about as wide as the prior box."""
    rng = np.random.default_rng(6)
    X = _path(80, rng)
    y = -50.0 + rng.normal(0, 2.0, 80)
    box = PriorBox(np.zeros(2), np.array([3.0, 2.0]))
    p = ap_posterior(X, y, DenseNoise(4.0 * np.eye(80)), box)
    assert p.var > 0.3 * box.moments().cov.trace() / 2


def test_sample_set_merges_the_closest_pair_keeping_weighted_means() -> None:
    from agents.estimation.samples import SampleSet

    s = SampleSet(3)
    for x, y in [((0.0, 0.0), -40.0), ((1.0, 0.0), -42.0), ((1.01, 0.0), -44.0), ((3.0, 0.0), -50.0)]:
        s.add(x, y)
    assert s.n == 3 and s.merged == 1
    np.testing.assert_allclose(s.X[1], (1.005, 0.0))
    assert s.y[1] == pytest.approx(-43.0) and list(s.w) == [1.0, 2.0, 1.0]
    assert s.y @ s.w == pytest.approx(-40 - 42 - 44 - 50)  # nothing forgotten


def test_sample_set_merges_the_same_pair_as_a_full_distance_matrix() -> None:
    """The incremental nearest-neighbour bookkeeping merges the pair a brute-force search finds."""
    from agents.estimation.samples import SampleSet

    rng = np.random.default_rng(3)
    s = SampleSet(40)
    for _ in range(300):
        x = rng.normal(size=2) * 0.3
        X = np.vstack([s.X, x])
        w = np.append(s.w, 1.0)
        s.add(x, float(rng.normal()))
        d2 = ((s.X[:, None, :] - s.X[None, :, :]) ** 2).sum(-1)
        np.fill_diagonal(d2, np.inf)
        np.testing.assert_allclose(s.nn_d2, d2.min(axis=1))
        if len(X) > s.capacity:
            full = ((X[:, None, :] - X[None, :, :]) ** 2).sum(-1)
            np.fill_diagonal(full, np.inf)
            i, j = np.unravel_index(int(np.argmin(full)), full.shape)
            merged = (w[i] * X[i] + w[j] * X[j]) / (w[i] + w[j])
            assert np.min(np.hypot(*(s.X - merged).T)) < 1e-12
    assert s.w.sum() == pytest.approx(300.0) and s.n == 40


def test_mixture_has_the_moments_of_the_mixed_gaussians() -> None:
    """Moment matching of a two-part mixture against sampling it; the spread between the parts'
    means counts as discrepancy; one part is returned as it is."""
    rng = np.random.default_rng(5)
    X = _path(40, rng)
    y = _rssi(X, np.array([0.8, 0.3]), 2.0, rng)
    box = PriorBox(np.zeros(2), np.array([3.0, 2.0]))
    a = ap_posterior(X, y, DenseNoise(4.0 * np.eye(40)), box, BASE_PRIOR)
    b = ap_posterior(X, y + 3.0 * X[:, 0], DenseNoise(4.0 * np.eye(40)), box, BASE_PRIOR)
    assert mixture([(1.0, a)]) is a
    m = mixture([(0.3, a), (0.7, b)])
    n = 400_000
    pick = rng.random(n) < 0.3
    draws = np.where(pick[:, None], rng.multivariate_normal(a.mean, a.cov, n),
                     rng.multivariate_normal(b.mean, b.cov, n))
    np.testing.assert_allclose(m.mean, draws.mean(0), atol=0.01)
    np.testing.assert_allclose(m.cov, np.cov(draws.T), atol=0.02, rtol=0.02)
    d = a.mean - b.mean
    assert m.discrepancy is not None
    np.testing.assert_allclose(m.discrepancy, 0.21 * np.outer(d, d))
    assert m.mode is b.mode and m.beta == b.beta


def test_single_precision_forms_give_the_double_precision_posterior() -> None:
    """The candidates' forms in single precision (centred rows) move the posterior by far less
    than its std, and equal the double-precision forms to SINGLE_REL_ERR of their size."""
    rng = np.random.default_rng(4)
    X = _path(300, rng, span=2.0)
    y = _rssi(X, np.array([1.5, -0.8]), 3.0, rng)
    K = kernel("rbf", X, X, 9.0, 0.3) + kernel("matern12", X, X, 4.0, 1.5) + 4.0 * np.eye(300)
    box = PriorBox(np.zeros(2), np.array([3.2, 2.0]))
    G = log_distance(rng.uniform(-3.0, 3.0, (900, 2)), X)
    noise = DenseNoise(K)
    st = _stats(noise, y)
    exact = noise.quad_rows(G)
    np.testing.assert_allclose(noise.quad_rows_single(G, st.v, st.oko), exact, rtol=SINGLE_REL_ERR)
    single = ap_posterior(X, y, DenseNoise(K), box)
    double = ap_posterior(X, y, DenseNoise(K), box, single=False)
    sd = np.sqrt(np.linalg.eigvalsh(double.cov)[0])
    assert 0.0 < np.linalg.norm(single.mean - double.mean) <= 1e-4 * sd  # single precision was used
    np.testing.assert_allclose(single.cov, double.cov, rtol=1e-4)


def test_single_precision_falls_back_where_its_error_could_count() -> None:
    """Near-noiseless readings make every form huge: the bound fails and the level is computed
    in double precision, to the bit."""
    rng = np.random.default_rng(5)
    X = _path(60, rng)
    y = _rssi(X, np.array([0.3, 0.2]), 0.01, rng)
    box = PriorBox(np.zeros(2), np.array([1.0, 1.0]))
    single = ap_posterior(X, y, DenseNoise(1e-4 * np.eye(60)), box)
    double = ap_posterior(X, y, DenseNoise(1e-4 * np.eye(60)), box, single=False)
    np.testing.assert_array_equal(single.mean, double.mean)
    np.testing.assert_array_equal(single.cov, double.cov)


def test_distance_rows_are_computed_once_per_grid() -> None:
    rng = np.random.default_rng(6)
    X = _path(20, rng)
    rows = DistanceRows(X)
    C = rng.uniform(-1.0, 1.0, (9, 2))
    first = rows.of(C)
    np.testing.assert_array_equal(first, log_distance(C, X))
    assert rows.of(C.copy()) is first  # the same grid by value
    assert rows.of(C + 1e-9) is not first
    y = _rssi(X, np.array([0.3, 0.2]), 1.0, rng)
    box = PriorBox(np.zeros(2), np.array([1.0, 1.0]))
    shared = ap_posterior(X, y, DenseNoise(np.eye(20)), box, rows=rows)
    alone = ap_posterior(X, y, DenseNoise(np.eye(20)), box)
    np.testing.assert_array_equal(shared.mean, alone.mean)
    with pytest.raises(EstimationError, match="expected rows of the"):
        ap_posterior(X[:10], y[:10], DenseNoise(np.eye(10)), box, rows=rows)
