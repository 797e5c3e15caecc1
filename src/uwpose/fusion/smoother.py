"""What the causal pass stores for offline smoothing, and the RTS smoother over it.

An *epoch* is a moment the filter conditioned on something (the start, each accepted
update, each camera frame). Between two epochs the filter only predicts, so the
intermediate IMU steps need not be stored: the Rauch-Tung-Striebel recursion runs on
the epochs with the product F of the step Jacobians between them and the predicted
covariance at the later one (exact for a linear model, as marginalising the
intermediate states is). On the manifold (docs/fusion.md, "Smoother"):

    G_k    = P_k|k F_k+1^T P_k+1|k^-1
    x_k|N  = x_k|k [+] G_k (x_k+1|N [-] x_k+1|k)
    P_k|N  = P_k|k + G_k (P_k+1|N - P_k+1|k) G_k^T

Storage is three 15 x 15 matrices per epoch (5.4 kB), about 0.2 MB per second at
camera 10 Hz, depth 20 Hz and DVL 10 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from uwpose.fusion.ekf import NominalState


@dataclass
class History:
    """Per epoch: the filtered state and covariance, and (from the second epoch on) the
    transition from the previous epoch and the predicted state and covariance."""

    t: list[float] = field(default_factory=list)
    posterior: list[NominalState] = field(default_factory=list)
    posterior_cov: list[np.ndarray] = field(default_factory=list)
    prior: list[NominalState | None] = field(default_factory=list)
    prior_cov: list[np.ndarray | None] = field(default_factory=list)
    transition: list[np.ndarray | None] = field(default_factory=list)

    def start(self, t: float, state: NominalState, covariance: np.ndarray) -> None:
        self.t.append(t)
        self.posterior.append(state.copy())
        self.posterior_cov.append(covariance.copy())
        self.prior.append(None)
        self.prior_cov.append(None)
        self.transition.append(None)

    def add(
        self,
        t: float,
        prior: NominalState,
        prior_cov: np.ndarray,
        transition: np.ndarray,
        state: NominalState,
        covariance: np.ndarray,
    ) -> None:
        self.t.append(t)
        self.prior.append(prior)
        self.prior_cov.append(prior_cov)
        self.transition.append(transition)
        self.posterior.append(state.copy())
        self.posterior_cov.append(covariance.copy())

    def __len__(self) -> int:
        return len(self.t)


def rts(history: History) -> tuple[list[NominalState], list[np.ndarray]]:
    """Smoothed states and covariances at every epoch of ``history``."""
    n = len(history)
    states: list[NominalState] = [None] * n  # type: ignore[list-item]
    covs: list[np.ndarray] = [None] * n  # type: ignore[list-item]
    states[-1], covs[-1] = history.posterior[-1].copy(), history.posterior_cov[-1].copy()
    for k in range(n - 2, -1, -1):
        post, post_cov = history.posterior[k], history.posterior_cov[k]
        prior, prior_cov = history.prior[k + 1], history.prior_cov[k + 1]
        f = history.transition[k + 1]
        # G = P F^T P_pred^-1, from P_pred G^T = F P (P_pred symmetric positive definite).
        gain = cho_solve(cho_factor(prior_cov), f @ post_cov).T
        states[k] = post.boxplus(gain @ states[k + 1].boxminus(prior))
        cov = post_cov + gain @ (covs[k + 1] - prior_cov) @ gain.T
        covs[k] = 0.5 * (cov + cov.T)
    return states, covs
