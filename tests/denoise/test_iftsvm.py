"""IFT-SVM: known boundaries, the membership definitions, the dual QPs and persistence."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from selfmodel.denoise.iftsvm.svm import IFTSVM, fuzzy_scores


def _margin_line(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    X = rng.uniform(-1, 1, (4 * n, 2))
    v = X[:, 0] + 0.5 * X[:, 1] - 0.1
    X = X[np.abs(v) > 0.15][:n]
    return X, np.where(X[:, 0] + 0.5 * X[:, 1] > 0.1, 1, -1)


def _ring(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    X = rng.uniform(-1, 1, (4 * n, 2))
    r = np.sqrt((X**2).sum(1))
    X = X[np.abs(r - 0.6) > 0.1][:n]
    return X, np.where((X**2).sum(1) < 0.36, 1, -1)


def _acc(model: IFTSVM, X: np.ndarray, y: np.ndarray) -> float:
    return float((model.predict(torch.tensor(X, dtype=torch.float32)).numpy() == y).mean())


@pytest.mark.parametrize("fuzzy", [True, False])
def test_linear_boundary(fuzzy: bool) -> None:
    rng = np.random.default_rng(0)
    X, y = _margin_line(rng, 300)
    Xt, yt = _margin_line(rng, 2000)
    assert _acc(IFTSVM(kernel="linear", fuzzy=fuzzy).fit(X, y), Xt, yt) >= 0.99


@pytest.mark.parametrize("fuzzy", [True, False])
def test_circle_boundary_rbf(fuzzy: bool) -> None:
    rng = np.random.default_rng(1)
    X, y = _ring(rng, 300)
    Xt, yt = _ring(rng, 2000)
    model = IFTSVM(kernel="rbf", gamma=1.0, fuzzy=fuzzy, reduced=60).fit(X, y)
    assert _acc(model, Xt, yt) >= 0.98
    assert (
        IFTSVM(kernel="linear").fit(X, y) is not None
        and _acc(IFTSVM(kernel="linear").fit(X, y), Xt, yt) < 0.9
    )


def test_memberships_by_hand() -> None:
    # 1-D points, linear kernel: class +1 at 0, 2, 4 (centre 2, radius 2); class -1 at 5, 6, 13 (centre 8,
    # radius 5). Median pairwise distance 4, alpha 0.5 -> neighbourhood radius 2.
    x = np.array([0.0, 2.0, 4.0, 5.0, 6.0, 13.0])[:, None]
    y = np.array([1, 1, 1, -1, -1, -1])
    d = 1e-6
    mu, rho, nu, s, radius = fuzzy_scores(x @ x.T, y, alpha=0.5, delta=d)
    assert radius == pytest.approx(2.0)
    exp_mu = [1 - 2 / (2 + d), 1.0, 1 - 2 / (2 + d), 1 - 3 / (5 + d), 1 - 2 / (5 + d), 1 - 5 / (5 + d)]
    np.testing.assert_allclose(mu, exp_mu, atol=1e-9)
    np.testing.assert_allclose(rho, [0, 0, 2 / 3, 1 / 2, 1 / 2, 0], atol=1e-12)
    np.testing.assert_allclose(nu, (1 - np.array(exp_mu)) * rho, atol=1e-12)
    exp_s = [exp_mu[0], 1.0, 0.0, 0.7 / 1.3, 0.8 / 1.2, exp_mu[5]]
    np.testing.assert_allclose(s, exp_s, atol=1e-6)
    assert np.all(mu + nu <= 1 + 1e-12)


def test_fit_exposes_memberships_and_plain_mode() -> None:
    rng = np.random.default_rng(2)
    X, y = _margin_line(rng, 80)
    m = IFTSVM(kernel="linear", alpha=0.5).fit(X, y)
    Xs = (X - X.mean(0)) / X.std(0)
    mu, rho, nu, s, _ = fuzzy_scores(Xs @ Xs.T, y, 0.5, m.delta)
    np.testing.assert_allclose(m.mu_, mu, atol=1e-9)
    np.testing.assert_allclose(m.s_, s, atol=1e-9)
    assert IFTSVM(kernel="linear", fuzzy=False).fit(X, y).s_.min() == 1.0


def test_label_noise_linear_fuzzy_at_least_plain() -> None:
    accs = {True: [], False: []}
    for seed in range(6):
        rng = np.random.default_rng(seed)
        X = rng.uniform(-1, 1, (300, 2))
        y = np.where(X[:, 0] + 0.5 * X[:, 1] > 0.1, 1, -1)
        yn = np.where(rng.random(300) < 0.25, -y, y)
        Xt = rng.uniform(-1, 1, (2000, 2))
        yt = np.where(Xt[:, 0] + 0.5 * Xt[:, 1] > 0.1, 1, -1)
        for fuzzy in (True, False):
            accs[fuzzy].append(_acc(IFTSVM(kernel="linear", fuzzy=fuzzy, alpha=0.3).fit(X, yn), Xt, yt))
    assert np.mean(accs[True]) >= np.mean(accs[False])


def test_duals_box_kkt_and_optimum() -> None:
    rng = np.random.default_rng(3)
    X, y = _margin_line(rng, 120)
    y = np.where(rng.random(len(y)) < 0.1, -y, y)  # overlap, so that some constraints are active
    m = IFTSVM(kernel="linear", C1=0.1, C2=0.5, C3=0.1, C4=0.5).fit(X, y)
    for a, ub, grad in ((m.dual_alpha_, m.upper1_, m.grad1_), (m.dual_gamma_, m.upper2_, m.grad2_)):
        assert np.all(a >= 0) and np.all(a <= ub + 1e-12)
        tol = 1e-3
        free = ub > 1e-12  # s = 0 pins a coordinate at 0 = its upper bound
        assert np.all(grad[(a <= 1e-12) & free] <= tol)  # at the lower bound going up cannot help
        assert np.all(grad[a >= ub - 1e-12] >= -tol)
        inside = (a > 1e-12) & (a < ub - 1e-12)
        assert inside.any() and np.all(np.abs(grad[inside]) <= tol)
    # Independent check of plane 1: build the dual from the definitions and solve it with L-BFGS-B.
    Xs = (X - X.mean(0)) / X.std(0)
    H = np.hstack([Xs[y == 1], np.ones(((y == 1).sum(), 1))])
    G = np.hstack([Xs[y == -1], np.ones(((y == -1).sum(), 1))])
    Minv = np.linalg.inv(H.T @ H + 0.1 * np.eye(3))
    Q = G @ Minv @ G.T
    res = minimize(
        lambda a: 0.5 * a @ Q @ a - a.sum(),
        np.zeros(len(Q)),
        jac=lambda a: Q @ a - 1,
        bounds=[(0, u) for u in m.upper1_],
        method="L-BFGS-B",
        options={"ftol": 1e-14, "gtol": 1e-10},
    )
    assert m.objective1_ == pytest.approx(-res.fun, rel=1e-5)
    np.testing.assert_allclose(m.u1.numpy(), -Minv @ G.T @ m.dual_alpha_, rtol=1e-4, atol=1e-5)


def test_both_planes_used() -> None:
    rng = np.random.default_rng(4)
    X, y = _ring(rng, 300)
    m = IFTSVM(kernel="rbf", gamma=1.0, reduced=60).fit(X, y)
    d1, d2 = m.decision_function(torch.tensor(X, dtype=torch.float32))
    pos, neg = torch.tensor(y == 1), torch.tensor(y == -1)
    assert d1[pos].mean() < d1[neg].mean() and d2[neg].mean() < d2[pos].mean()
    p = m.predict_proba(torch.tensor(X, dtype=torch.float32))
    assert torch.all((p >= 0) & (p <= 1))
    assert torch.equal(m.predict(torch.tensor(X, dtype=torch.float32)), torch.where(p >= 0.5, 1, -1))


def test_state_dict_round_trip_and_gradient() -> None:
    rng = np.random.default_rng(5)
    X, y = _ring(rng, 200)
    m = IFTSVM(kernel="rbf", gamma=2.0, reduced=40).fit(X, y)
    fresh = IFTSVM(kernel="linear")
    fresh.load_state_dict(m.state_dict())
    Xt = torch.tensor(X, dtype=torch.float32, requires_grad=True)
    p = fresh.predict_proba(Xt)
    torch.testing.assert_close(p, m.predict_proba(Xt))
    assert fresh.kernel == "rbf" and fresh.gamma_ == 2.0
    p.sum().backward()
    assert Xt.grad is not None and Xt.grad.abs().sum() > 0
    bad = m.state_dict()
    bad["_extra_state"] = {"model": "something-else"}
    with pytest.raises(ValueError, match="not an iftsvm"):
        IFTSVM().load_state_dict(bad)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="kernel"):
        IFTSVM(kernel="poly")
    with pytest.raises(ValueError, match="C2"):
        IFTSVM(C2=0)
    with pytest.raises(ValueError, match="both labels"):
        IFTSVM().fit(np.zeros((4, 2)), np.ones(4))
    with pytest.raises(ValueError, match="not fitted"):
        IFTSVM().predict(torch.zeros(3, 2))
