"""Intuitionistic Fuzzy Twin Support Vector Machine (Rezvani, Wang & Pourpanah, IEEE TFS 2019).

The formulation is the paper's. Fitting runs in float64 numpy (small dense QPs
solved by clipped dual coordinate descent, Peng et al. 2014); inference is vectorised torch, differentiable
in the input, so the fitted classifier can sit inside a denoiser ``nn.Module`` and be saved with it
(everything that inference needs is a buffer or lives in ``get_extra_state``).

Kernel version: rows are mapped to the empirical kernel features ``K(x, Dᵀ)`` with ``D`` the training rows
or a random subset of ``reduced`` of them (the reduced kernel). Distances to the planes are ``|f_k(x)| /
‖w_k‖`` in that feature space.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from selfmodel.base.atomic import atomic_write_bytes

MODEL_ID = "iftsvm-v1"
#: Where ``python -m selfmodel.denoise.iftsvm.fit`` ships the fitted guided filters (``weights="default"``).
WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
_KERNELS = ("linear", "rbf")


def kernel_matrix(X: np.ndarray, Z: np.ndarray, kernel: str, gamma: float) -> np.ndarray:
    """Kernel between the rows of X (n, d) and Z (m, d): (n, m). RBF is exp(-gamma ‖x - z‖²)."""
    if kernel == "linear":
        return X @ Z.T
    sq = (X * X).sum(1)[:, None] + (Z * Z).sum(1)[None, :] - 2.0 * X @ Z.T
    return np.exp(-gamma * np.maximum(sq, 0.0))


def kernel_distances(K: np.ndarray) -> np.ndarray:
    """Pairwise feature-space distances ‖φ(x_i) - φ(x_j)‖ from a square kernel matrix K (n, n)."""
    diag = np.diag(K)
    return np.sqrt(np.maximum(diag[:, None] + diag[None, :] - 2.0 * K, 0.0))


def fuzzy_scores(
    K: np.ndarray, y: np.ndarray, alpha: float, delta: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Intuitionistic fuzzy memberships of every training point (Rezvani et al., section III).

    Args:
        K: (n, n) kernel matrix of the training rows.
        y: (n,) labels in {+1, -1}.
        alpha: neighbourhood radius as a fraction of the median pairwise kernel distance (off-diagonal).
        delta: small positive constant in μ = 1 - d / (r + δ).

    Returns:
        mu, rho, nu, s (each (n,)) and the absolute neighbourhood radius. ρ_i is the share of points of the
        other class among the points j ≠ i within kernel distance radius of x_i (0 when there are none).
    """
    n = len(y)
    mu = np.empty(n)
    for label in (1, -1):
        idx = np.flatnonzero(y == label)
        Kc = K[np.ix_(idx, idx)]
        d2 = np.diag(Kc) - 2.0 * Kc.mean(1) + Kc.mean()
        d = np.sqrt(np.maximum(d2, 0.0))
        mu[idx] = 1.0 - d / (d.max() + delta)
    dist = kernel_distances(K)
    off = ~np.eye(n, dtype=bool)
    radius = float(alpha * np.median(dist[off])) if n > 1 else 0.0
    near = (dist <= radius) & off
    other = y[None, :] != y[:, None]
    count = near.sum(1)
    rho = np.where(count > 0, (near & other).sum(1) / np.maximum(count, 1), 0.0)
    nu = (1.0 - mu) * rho
    s = np.where(nu == 0.0, mu, np.where(mu <= nu, 0.0, (1.0 - nu) / np.maximum(2.0 - mu - nu, 1e-12)))
    return mu, rho, nu, s, radius


def clipdcd(Q: np.ndarray, upper: np.ndarray, max_iter: int, tol: float) -> tuple[np.ndarray, int]:
    """Clipped dual coordinate descent for max eᵀa - ½ aᵀQa subject to 0 ≤ a ≤ upper.

    Each step moves the single coordinate whose clipped Newton step gives the largest objective gain; it stops
    when that gain falls below ``tol`` (or after ``max_iter`` steps). Returns the solution and the step count.
    """
    m = Q.shape[0]
    a = np.zeros(m)
    grad = np.ones(m)  # gradient of the objective, e - Q a
    diag = np.maximum(np.diag(Q).copy(), 1e-12)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        # Feasible ascent directions only: up where grad > 0 and a < upper, down where grad < 0 and a > 0.
        movable = ((grad > 0) & (a < upper)) | ((grad < 0) & (a > 0))
        gain = np.where(movable, grad * grad / diag, 0.0)
        i = int(np.argmax(gain))
        if gain[i] <= tol:
            break
        new = min(max(a[i] + grad[i] / diag[i], 0.0), upper[i])
        step = new - a[i]
        a[i] = new
        grad -= step * Q[:, i]
    return a, it


#: Rows of the kernel matrix built at once at inference without autograd (:meth:`IFTSVM.plane_values`): 512
#: rows against a 300-row basis is a 600 kB buffer, which stays in a core's cache.
CHUNK = 512
_LOG2E = 1.0 / math.log(2.0)


class IFTSVM(nn.Module):
    """Intuitionistic fuzzy twin SVM classifier for labels {+1, -1}.

    Args:
        kernel: "linear" or "rbf".
        gamma: RBF width exp(-gamma ‖x - z‖²) on standardised features; None gives 1 / n_features.
        C1, C3: Tikhonov terms of the two planes (> 0).
        C2, C4: penalties on the slack of class -1 (plane 1) and class +1 (plane 2) (> 0).
        alpha: neighbourhood radius for ρ, as a fraction of the median pairwise kernel distance (> 0).
        delta: δ in μ = 1 - d / (r + δ) (> 0).
        fuzzy: False gives the plain twin SVM (every score s = 1).
        reduced: number of basis rows of the reduced kernel (RBF only), None for all training rows.
        max_iter: clipDCD step limit per QP; tol: its stopping gain.
        seed: seed of the basis subset draw.

    With the RBF kernel every φ(x) has unit norm, so distances to a class centre are compressed near the
    class radius and μ is small for most points; ν = (1 − μ)ρ then reaches μ wherever ρ is moderate, and those
    points get s = 0. That is the published scheme; on label noise it helps with the linear kernel here more
    than with the RBF kernel (see the tests and the fit report).

    After ``fit``: ``mu_``, ``rho_``, ``nu_``, ``s_`` (per training row, in input order), ``dual_alpha_``,
    ``dual_gamma_`` and their box bounds ``upper1_``/``upper2_``, and the clipDCD gradients
    ``grad1_``/``grad2_``.
    """

    def __init__(
        self,
        kernel: str = "rbf",
        gamma: float | None = None,
        C1: float = 1e-2,
        C2: float = 1.0,
        C3: float = 1e-2,
        C4: float = 1.0,
        alpha: float = 0.5,
        delta: float = 1e-4,
        fuzzy: bool = True,
        reduced: int | None = None,
        max_iter: int = 20000,
        tol: float = 1e-8,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if kernel not in _KERNELS:
            raise ValueError(f"kernel must be one of {_KERNELS}, got {kernel!r}")
        for name, v in (("C1", C1), ("C2", C2), ("C3", C3), ("C4", C4), ("alpha", alpha), ("delta", delta)):
            if not v > 0:
                raise ValueError(f"{name} must be > 0, got {v}")
        if gamma is not None and not gamma > 0:
            raise ValueError(f"gamma must be > 0 or None, got {gamma}")
        if reduced is not None and reduced < 1:
            raise ValueError(f"reduced must be a positive integer or None, got {reduced}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter}")
        self.kernel, self.gamma = kernel, gamma
        self.C1, self.C2, self.C3, self.C4 = C1, C2, C3, C4
        self.alpha, self.delta, self.fuzzy = alpha, delta, fuzzy
        self.reduced, self.max_iter, self.tol, self.seed = reduced, max_iter, tol, seed
        self.gamma_: float = 0.0
        for name in ("mean", "scale", "basis", "u1", "u2"):
            self.register_buffer(name, torch.empty(0))

    @property
    def fitted(self) -> bool:
        return self.u1.numel() > 0

    # ---------------------------------------------------------------- fitting
    def fit(self, X: torch.Tensor | np.ndarray, y: torch.Tensor | np.ndarray) -> IFTSVM:
        """Fit on X (n, d) finite features and y (n,) labels in {+1, -1}, both classes present."""
        X = np.asarray(torch.as_tensor(X).detach().cpu(), dtype=np.float64)
        y = np.asarray(torch.as_tensor(y).detach().cpu()).astype(np.float64).reshape(-1)
        if X.ndim != 2 or X.shape[0] != y.shape[0]:
            raise ValueError(f"X must be (n, d) with n = len(y) = {y.shape[0]}, got {X.shape}")
        if not np.isfinite(X).all():
            raise ValueError("X must be finite, got NaN or inf entries")
        if not np.isin(y, (1.0, -1.0)).all() or len(np.unique(y)) != 2:
            raise ValueError(f"y must hold both labels +1 and -1 and nothing else, got {np.unique(y)[:5]}")
        mean = X.mean(0)
        scale = X.std(0)
        scale = np.where(scale > 1e-12, scale, 1.0)
        Xs = (X - mean) / scale
        self.gamma_ = float(self.gamma) if self.gamma is not None else 1.0 / X.shape[1]

        K = kernel_matrix(Xs, Xs, self.kernel, self.gamma_)
        mu, rho, nu, s, radius = fuzzy_scores(K, y, self.alpha, self.delta)
        self.mu_, self.rho_, self.nu_ = mu, rho, nu
        self.s_ = s if self.fuzzy else np.ones_like(s)
        self.radius_ = radius

        if self.kernel == "linear":
            basis = np.zeros((0, X.shape[1]))
            F = Xs
        else:
            rng = np.random.default_rng(self.seed)
            n = len(y)
            idx = (
                np.arange(n)
                if self.reduced is None or self.reduced >= n
                else rng.choice(n, self.reduced, False)
            )
            basis = Xs[np.sort(idx)]
            F = K[:, np.sort(idx)]
        pos, neg = y == 1, y == -1
        ones = lambda k: np.ones((k, 1))  # noqa: E731
        H = np.hstack([F[pos], ones(pos.sum())])
        G = np.hstack([F[neg], ones(neg.sum())])
        eye = np.eye(H.shape[1])
        HtH_inv_Gt = np.linalg.solve(H.T @ H + self.C1 * eye, G.T)
        GtG_inv_Ht = np.linalg.solve(G.T @ G + self.C3 * eye, H.T)
        Q1 = G @ HtH_inv_Gt
        Q2 = H @ GtG_inv_Ht
        self.upper1_ = self.C2 * self.s_[neg]
        self.upper2_ = self.C4 * self.s_[pos]
        a, self.iters1_ = clipdcd(Q1, self.upper1_, self.max_iter, self.tol)
        g, self.iters2_ = clipdcd(Q2, self.upper2_, self.max_iter, self.tol)
        self.dual_alpha_, self.dual_gamma_ = a, g
        self.grad1_, self.grad2_ = 1.0 - Q1 @ a, 1.0 - Q2 @ g
        self.objective1_ = float(a.sum() - 0.5 * a @ Q1 @ a)
        self.objective2_ = float(g.sum() - 0.5 * g @ Q2 @ g)
        u1 = -HtH_inv_Gt @ a
        u2 = GtG_inv_Ht @ g

        dt = torch.float32
        self.mean = torch.as_tensor(mean, dtype=dt)
        self.scale = torch.as_tensor(scale, dtype=dt)
        self.basis = torch.as_tensor(basis, dtype=dt)
        self.u1 = torch.as_tensor(u1, dtype=dt)
        self.u2 = torch.as_tensor(u2, dtype=dt)
        return self

    # -------------------------------------------------------------- inference
    def _check_rows(self, X: torch.Tensor) -> None:
        if not self.fitted:
            raise ValueError("IFTSVM is not fitted: call fit(X, y) or load a fitted state first")
        if X.ndim != 2 or X.shape[1] != self.mean.shape[0]:
            raise ValueError(f"X must be (n, {self.mean.shape[0]}), got {tuple(X.shape)}")

    def _kernel_operands(self, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Rows A and matrix M with ``A @ M`` the kernel's log₂ (RBF) or the features themselves (linear, M None).

        exp(-γ max(‖x - z‖², 0)) = 2^min(log₂e (2γ x·z - γ‖z‖² - γ‖x‖²), 0): the argument is one product of
        [x, 1, ‖x‖²] with log₂e [2γ z; -γ‖z‖²; -γ]; base 2 because torch's exp2 is about twice as fast as exp.
        """
        Xs = (X.to(self.mean.dtype) - self.mean) / self.scale
        if self.kernel == "linear":
            return Xs, None
        g, Z = self.gamma_ * _LOG2E, self.basis
        M = torch.cat([2.0 * g * Z.T, -g * (Z * Z).sum(1)[None, :], torch.full_like(Z[:, :1].T, -g)])
        return torch.cat([Xs, torch.ones_like(Xs[:, :1]), (Xs * Xs).sum(1, keepdim=True)], dim=1), M

    def _features(self, X: torch.Tensor) -> torch.Tensor:
        """Kernel features ``K(x, basis)`` (RBF) or standardised rows (linear) of X (n, d): (n, m)."""
        self._check_rows(X)
        A, M = self._kernel_operands(X)
        return A if M is None else (A @ M).clamp_max(0.0).exp2()

    def plane_values(self, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Signed values f_k(x) = w_kᵀ k(x) + b_k of both planes for X (n, d): two (n,) tensors.

        Both planes are one product with the kernel rows. Without autograd the kernel is built for
        :data:`CHUNK` rows at a time into one reused buffer (an image batch has ~10⁶ pixels: their whole kernel
        matrix against the basis would not fit in cache, nor comfortably in memory, and a fresh block per
        chunk costs page faults); with autograd, in one piece."""
        X = torch.as_tensor(X)
        self._check_rows(X)
        U = torch.stack([self.u1[:-1], self.u2[:-1]], dim=1)  # (m, 2)
        b = torch.stack([self.u1[-1], self.u2[-1]])
        A, M = self._kernel_operands(X)
        if M is None or (torch.is_grad_enabled() and (A.requires_grad or U.requires_grad)):
            out = torch.addmm(b, A if M is None else (A @ M).clamp_max(0.0).exp2(), U)
            return out[:, 0], out[:, 1]
        # Transposed, so that each product's long side is the pixels: (m, chunk) kernel columns, then (2, chunk)
        # plane values; about twice as fast as the row layout on a CPU.
        AT, MT, UT = A.T.contiguous(), M.T.contiguous(), U.T.contiguous()
        out = torch.empty((2, len(A)), dtype=A.dtype, device=A.device)
        buf = torch.empty((MT.shape[0], min(CHUNK, len(A))), dtype=A.dtype, device=A.device)
        for i in range(0, len(A), CHUNK):
            a = AT[:, i : i + CHUNK]
            k = buf[:, : a.shape[1]]
            torch.mm(MT, a, out=k)
            k.clamp_max_(0.0).exp2_()
            torch.mm(UT, k, out=out[:, i : i + CHUNK])
        out += b[:, None]
        return out[0], out[1]

    def decision_function(self, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Distances (d1, d2) of X (n, d) to plane 1 (class +1) and plane 2 (class -1), each (n,) and ≥ 0."""
        f1, f2 = self.plane_values(X)
        return f1.abs() / self.u1[:-1].norm().clamp_min(1e-12), f2.abs() / self.u2[:-1].norm().clamp_min(
            1e-12
        )

    def predict_proba(self, X: torch.Tensor) -> torch.Tensor:
        """Soft output p₊ = d2 / (d1 + d2) in [0, 1] for X (n, d): (n,)."""
        d1, d2 = self.decision_function(X)
        return d2 / (d1 + d2).clamp_min(1e-12)

    def predict(self, X: torch.Tensor) -> torch.Tensor:
        """Label of the nearer plane, +1 or -1, for X (n, d): (n,) int64."""
        d1, d2 = self.decision_function(X)
        return torch.where(d1 <= d2, 1, -1)

    def forward(self, X: torch.Tensor) -> torch.Tensor:
        return self.predict_proba(X)

    # ------------------------------------------------------------ persistence
    def get_extra_state(self) -> dict:
        return {
            "model": MODEL_ID,
            "kernel": self.kernel,
            "gamma": self.gamma_,
            "hyper": [self.C1, self.C2, self.C3, self.C4, self.alpha, self.delta],
            "fuzzy": self.fuzzy,
        }

    def set_extra_state(self, state: dict) -> None:
        if not isinstance(state, dict) or state.get("model") != MODEL_ID:
            got = state.get("model") if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"state is not an {MODEL_ID} model (got {got!r})")
        self.kernel, self.gamma_, self.fuzzy = state["kernel"], float(state["gamma"]), bool(state["fuzzy"])
        self.C1, self.C2, self.C3, self.C4, self.alpha, self.delta = state["hyper"]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # type: ignore[override]
        # Fitted shapes depend on the data: resize the buffers to the incoming ones before the copy.
        for name in ("mean", "scale", "basis", "u1", "u2"):
            key = prefix + name
            if key in state_dict:
                setattr(self, name, torch.empty_like(state_dict[key], dtype=torch.float32))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


def save_fitted(module: nn.Module, path: str | Path, name: str, config: dict) -> Path:
    """Write a fitted guided filter atomically: {"model": name, "config": config, "state_dict": ...}."""
    buf = io.BytesIO()
    state = {
        k: v.detach().cpu() if isinstance(v, torch.Tensor) else v for k, v in module.state_dict().items()
    }
    torch.save({"model": name, "config": dict(config), "state_dict": state}, buf)
    return atomic_write_bytes(path, buf.getvalue())


def read_fitted(path: str | Path, name: str, default_file: str) -> tuple[dict, dict]:
    """The ``(config, state_dict)`` of a file written by :func:`save_fitted` for the model ``name``.

    ``path="default"`` is ``WEIGHTS_DIR / default_file`` (the shipped model). Raises FileNotFoundError when
    the file is missing and ValueError when it holds another model. The module applies the config (the
    settings it was fitted with) and loads the state dict itself.
    """
    path = WEIGHTS_DIR / default_file if str(path) == "default" else Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"fitted model file {str(path)!r} not found; create it with "
            "python -m selfmodel.denoise.iftsvm.fit"
        )
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 (any unpickling failure means "not our file")
        raise ValueError(f"{str(path)!r} is not a fitted {name} model file ({type(exc).__name__})") from None
    if not isinstance(blob, dict) or blob.get("model") != name:
        got = blob.get("model") if isinstance(blob, dict) else type(blob).__name__
        raise ValueError(f"{str(path)!r} holds model {got!r}, expected {name!r}")
    return dict(blob.get("config") or {}), blob["state_dict"]
