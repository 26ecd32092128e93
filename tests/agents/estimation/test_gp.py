"""GP regression against scikit-learn as an oracle, gradients against finite differences,
incremental updates against refits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern, WhiteKernel

from agents.estimation.gp import (
    GaussianProcess,
    Hyper,
    HyperPrior,
    LogNormal,
    block_cv_log_score,
    fit_hyperparameters,
    log_marginal_likelihood,
)
from agents.estimation.kernels import kernel, sqdist
from agents.estimation.mean import MeanFunction
from swarm.errors import EstimationError

KERNELS = ["rbf", "matern12", "matern52"]
MATERN_NU = {"matern12": 0.5, "matern52": 2.5}


def _data(n: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.5, 1.5, (n, 2))
    y = -40 + 5 * np.sin(2 * X[:, 0]) * np.cos(X[:, 1]) + rng.normal(0, 1, n)
    return X, y


def _sk_kernel(kind: str, h: Hyper):
    base = RBF(h.length) if kind == "rbf" else Matern(h.length, nu=MATERN_NU[kind])
    return ConstantKernel(h.signal_var, "fixed") * base


@pytest.mark.parametrize("kind", KERNELS)
def test_posterior_matches_sklearn(kind: str) -> None:
    X, y = _data()
    h = Hyper(signal_var=9.0, length=0.6, noise_var=1.3)
    gp = GaussianProcess(kind, "constant", 500, h)
    gp.fit(X, y, optimize=False)
    c = gp.mean_fn.params[0]
    sk = GaussianProcessRegressor(_sk_kernel(kind, h), alpha=h.noise_var, optimizer=None)
    sk.fit(X, y - c)
    P = np.random.default_rng(1).uniform(-2, 2, (50, 2))
    mu, sd = sk.predict(P, return_std=True)
    np.testing.assert_allclose(gp.mean_at(P), mu + c, atol=1e-6)
    np.testing.assert_allclose(gp.var_at(P), sd**2, atol=1e-6)
    np.testing.assert_allclose(gp.log_marginal_likelihood(), sk.log_marginal_likelihood_value_, atol=1e-6)


@pytest.mark.parametrize("kind", KERNELS)
def test_gradient_matches_finite_differences(kind: str) -> None:
    X, y = _data(40)
    r = y - y.mean()
    r2 = sqdist(X, X)
    theta = np.log([4.0, 0.4, 0.8])
    _, g = log_marginal_likelihood(kind, r2, r, theta)
    eps = 1e-6
    fd = [(log_marginal_likelihood(kind, r2, r, theta + eps * e, False)[0]
           - log_marginal_likelihood(kind, r2, r, theta - eps * e, False)[0]) / (2 * eps) for e in np.eye(3)]
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", KERNELS)
def test_optimizer_no_worse_than_sklearn(kind: str) -> None:
    X, y = _data(80, seed=3)
    gp = GaussianProcess(kind, "constant", 500)
    gp.fit(X, y, rng=np.random.default_rng(0), restarts=2)
    c = gp.mean_fn.params[0]
    base = RBF(0.5, (0.03, 20.0)) if kind == "rbf" else Matern(0.5, (0.03, 20.0), nu=MATERN_NU[kind])
    k = ConstantKernel(1.0, (1e-2, 1e4)) * base + WhiteKernel(1.0, (1e-2, 1e3))
    sk = GaussianProcessRegressor(k, n_restarts_optimizer=3, random_state=0).fit(X, y - c)
    assert gp.log_marginal_likelihood() >= sk.log_marginal_likelihood_value_ - 1e-3


@pytest.mark.parametrize("kind", KERNELS)
@pytest.mark.parametrize("mean", ["constant", "path_loss"])
def test_incremental_add_equals_refit(kind: str, mean: str) -> None:
    X, y = _data(50)
    gp = GaussianProcess(kind, mean, 500, Hyper(5.0, 0.5, 1.0))
    gp.fit(X[:30], y[:30], optimize=False)
    for x, v in zip(X[30:], y[30:], strict=True):
        gp.add(x, v)
    ref = GaussianProcess(kind, mean, 500, gp.hyper)
    ref.mean_fn = gp.mean_fn
    ref.set_data(X, y)
    P = np.random.default_rng(2).uniform(-2, 2, (40, 2))
    np.testing.assert_allclose(gp.mean_at(P), ref.mean_at(P), atol=1e-8)
    np.testing.assert_allclose(gp.var_at(P), ref.var_at(P), atol=1e-8)


def test_bounded_set_evicts_closest_pair_and_stays_exact() -> None:
    X, y = _data(40)
    gp = GaussianProcess("rbf", "constant", 25, Hyper(5.0, 0.5, 1.0))
    gp.fit(X[:25], y[:25], optimize=False)
    for x, v in zip(X[25:], y[25:], strict=True):
        gp.add(x, v)
    assert gp.n == 25 and gp.evicted == 15
    np.testing.assert_array_equal(gp.X[-1], X[-1])  # the newest sample is always kept
    ref = GaussianProcess("rbf", "constant", 25, gp.hyper)
    ref.mean_fn = gp.mean_fn
    ref.set_data(gp.X, gp.y)
    P = np.random.default_rng(5).uniform(-2, 2, (30, 2))
    np.testing.assert_allclose(gp.mean_at(P), ref.mean_at(P), atol=1e-8)
    np.testing.assert_allclose(gp.var_at(P), ref.var_at(P), atol=1e-8)


def test_kronecker_grid_equals_pointwise() -> None:
    X, y = _data(70)
    for kind in KERNELS:
        gp = GaussianProcess(kind, "path_loss", 500).fit(X, y, rng=np.random.default_rng(0))
        xs, ys = np.linspace(-1, 1, 17), np.linspace(-0.5, 0.8, 11)
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        np.testing.assert_allclose(gp.mean_grid(xs, ys).ravel(), gp.mean_at(pts), atol=1e-9)


def test_mean_gradient_matches_finite_differences() -> None:
    X, y = _data(50)
    for kind in KERNELS:
        gp = GaussianProcess(kind, "path_loss", 500).fit(X, y, rng=np.random.default_rng(0))
        P = np.array([[0.3, -0.2], [1.1, 0.7]])
        eps = 1e-6
        fd = np.column_stack([(gp.mean_at(P + eps * e) - gp.mean_at(P - eps * e)) / (2 * eps) for e in np.eye(2)])
        np.testing.assert_allclose(gp.grad_mean(P), fd, rtol=1e-4, atol=1e-6)


def test_robust_to_duplicates_constant_and_tiny_data() -> None:
    X = np.zeros((10, 2))
    y = np.full(10, -50.0)
    gp = GaussianProcess("rbf", "path_loss", 100).fit(X, y, rng=np.random.default_rng(0))
    assert np.isfinite(gp.mean_at(np.array([[0.1, 0.1]]))).all()
    assert gp.mean_fn.kind == "constant"  # no geometry to fit a source to
    with pytest.raises(EstimationError, match="expected >= 2 samples"):
        GaussianProcess().fit(np.zeros((1, 2)), np.zeros(1))
    with pytest.raises(EstimationError, match="no samples"):
        GaussianProcess().mean_at(np.zeros((1, 2)))
    with pytest.raises(EstimationError, match="finite"):
        GaussianProcess().set_data(np.array([[0.0, np.nan]]), np.array([1.0]))


def test_checkpoint_round_trip() -> None:
    X, y = _data(30)
    gp = GaussianProcess("matern52", "path_loss", 100).fit(X, y, rng=np.random.default_rng(0))
    clone = GaussianProcess.from_state(gp.state())
    P = np.random.default_rng(9).uniform(-1, 1, (10, 2))
    np.testing.assert_allclose(clone.mean_at(P), gp.mean_at(P), atol=1e-10)
    assert isinstance(clone.mean_fn, MeanFunction)


def test_hyper_prior_gradient_matches_finite_differences() -> None:
    prior = HyperPrior(length=LogNormal(1.0, 0.7), signal_std=LogNormal(2.0, 0.5))
    theta = np.log([4.0, 0.3, 0.8])
    _, g = prior.log_density(theta)
    eps = 1e-6
    fd = [(prior.log_density(theta + eps * e)[0] - prior.log_density(theta - eps * e)[0]) / (2 * eps)
          for e in np.eye(3)]
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)


def test_tight_hyper_priors_pull_the_fit_to_their_medians() -> None:
    X, y = _data(60, seed=4)
    r = y - y.mean()
    free = fit_hyperparameters("matern12", X, r, Hyper(), np.random.default_rng(0))
    tight = fit_hyperparameters("matern12", X, r, Hyper(), np.random.default_rng(0),
                                hyper_prior=HyperPrior(LogNormal(3.0, 0.01), LogNormal(4.0, 0.01)))
    assert abs(np.log(tight.length / 3.0)) < 0.05 < abs(np.log(free.length / 3.0))
    # a prior on the std (dB) is one on the variance (dB^2): median 4 dB, variance 16 dB^2
    assert abs(np.log(tight.signal_var / 16.0)) < 0.05 < abs(np.log(free.signal_var / 16.0))


@pytest.mark.parametrize("kind", KERNELS)
def test_block_cv_score_equals_conditional_gaussians(kind: str) -> None:
    """R&W Eq. 5.12 for blocks through one inverse equals conditioning the joint Gaussian on the
    other blocks directly, with an explicit basis term and per-sample noise scales."""
    X, y = _data(40, seed=4)
    r = y - y.mean()
    h = Hyper(3.0, 0.7, 0.8)
    H = np.column_stack([np.ones(len(y)), X[:, 0]])
    extra = H @ np.diag([4.0, 0.5]) @ H.T
    scale = np.random.default_rng(1).uniform(0.5, 2.0, len(y))
    blocks = np.arange(len(y)) * 4 // len(y)
    C = kernel(kind, X, X, h.signal_var, h.length) + np.diag(h.noise_var * scale) + extra
    want = []
    for b in range(4):
        i, o = blocks == b, blocks != b
        gain = C[np.ix_(i, o)] @ np.linalg.inv(C[np.ix_(o, o)])
        want.append(multivariate_normal(gain @ r[o], C[np.ix_(i, i)] - gain @ C[np.ix_(o, i)]).logpdf(r[i]))
    got = block_cv_log_score(kind, X, r, h, blocks, extra, scale)
    np.testing.assert_allclose(got, want, rtol=1e-8)
