"""One-class SVM (Schölkopf et al. 1999) with an RBF kernel, in pure JAX.

The dual problem, on m rows drawn from the data (m = `max_samples`, default 1024):

    min_a  1/2 a^T K a   s.t.  0 <= a_i <= 1 / (nu m),  sum_i a_i = 1,

is solved under `jit` by SMO with second-order working-set selection, libsvm's
method, in a `lax.while_loop`. The loop stops when the KKT gap
max_{a_j>0} G_j - min_{a_i<C} G_i (G = K a) falls below `tol` * a^T K a, or
after `max_iter` steps; both the gap and the step count are returned in the
params so that callers can check convergence.
This is libsvm's problem with its variables scaled by 1/(nu m), so the decision
function g(x) - rho, g(x) = sum_i a_i k(x_i, x), ranks points as scikit-learn's
`OneClassSVM(nu, gamma)` does when both see the same rows.

Anomaly degree, in (0, 1]: A(x) = 2^(-g(x) / rho). It is monotone decreasing in
the decision function, 0.5 on the SVM's boundary (g = rho), above 0.5 outside
it and tending to 1 far from the data, the same reading as the isolation
forest's score.

Fit cost is O(m^2) memory and O(m^2) per solver step; score cost is O(N m).
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Optional, Union

import jax
import jax.numpy as jnp

from agpo_jax.detectors._checks import prepare
from agpo_jax.detectors._sampling import draw_subsample


class OCSVMParams(NamedTuple):
    """A fitted one-class SVM.

    support: [m, F] the subsampled rows (rows with alpha = 0 are inert).
    alpha:   [m] dual coefficients, summing to 1.
    rho:     [] offset; g(x) = rho on the boundary.
    gamma:   [] RBF width, k(x, y) = exp(-gamma |x - y|^2).
    gap:     [] final KKT gap relative to mean(G) (converged when <= tol).
    n_iter:  [] solver steps taken.
    """

    support: jax.Array
    alpha: jax.Array
    rho: jax.Array
    gamma: jax.Array
    gap: jax.Array
    n_iter: jax.Array


def rbf_kernel(x, y, gamma):
    """k(x_i, y_j) = exp(-gamma |x_i - y_j|^2), [N, M]."""
    sq = (jnp.sum(x * x, -1)[:, None] + jnp.sum(y * y, -1)[None, :] - 2.0 * x @ y.T)
    return jnp.exp(-gamma * jnp.maximum(sq, 0.0))


def _working_pair(alpha, grad, kernel_diag, kernel, upper):
    """Second-order working-set selection (Fan, Chen & Lin 2005, WSS 2).

    Moving mass delta from j to i changes the objective by
    delta (G_i - G_j) + delta^2 / 2 (K_ii + K_jj - 2 K_ij). i is the row with the
    smallest gradient that can still rise; j maximises the decrease among rows
    that can fall and have a larger gradient.
    """
    can_rise = alpha < upper * (1.0 - 1e-6)
    can_fall = alpha > upper * 1e-6
    i = jnp.argmin(jnp.where(can_rise, grad, jnp.inf))
    diff = grad - grad[i]  # b_it
    curvature = jnp.maximum(kernel_diag[i] + kernel_diag - 2.0 * kernel[i], 1e-12)  # a_it
    gain = jnp.where(can_fall & (diff > 0), diff * diff / curvature, -jnp.inf)
    j = jnp.argmax(gain)
    top = jnp.max(jnp.where(can_fall, grad, -jnp.inf))
    gap = top - grad[i]  # the maximal violation, as libsvm's stopping rule
    return i, j, gap


def solve_dual(kernel, upper, *, max_iter: int = 100_000, tol: float = 1e-3):
    """SMO (sequential minimal optimisation) on min 1/2 a^T K a over the capped simplex.

    Each step moves mass between two coefficients in closed form and updates the
    gradient G = K a in O(m). It stops once the KKT gap
    max_{a_j>0} G_j - min_{a_i<C} G_i is at most `tol` * a^T K a (libsvm's rule,
    made relative), or after `max_iter` steps.

    Args:
        kernel: [m, m] PSD kernel matrix.
        upper: [m] per-coordinate caps C_i (0 removes a row); sum(upper) >= 1.
    Returns:
        (alpha [m], relative gap [], steps taken [])
    """
    kernel_diag = jnp.diagonal(kernel)
    alpha0 = upper / upper.sum()  # feasible: each alpha0_i <= C_i
    grad0 = kernel @ alpha0

    def relative(gap, alpha, grad):
        return gap / jnp.maximum(jnp.sum(alpha * grad), 1e-12)

    def select(alpha, grad):
        i, j, gap = _working_pair(alpha, grad, kernel_diag, kernel, upper)
        return i, j, relative(gap, alpha, grad)

    def cond(carry):
        *_, gap, it = carry
        return (gap > tol) & (it < max_iter)

    def body(carry):
        alpha, grad, i, j, _, it = carry
        curvature = jnp.maximum(kernel_diag[i] + kernel_diag[j] - 2.0 * kernel[i, j], 1e-12)
        step = jnp.clip((grad[j] - grad[i]) / curvature, 0.0,
                        jnp.minimum(upper[i] - alpha[i], alpha[j]))
        alpha = alpha.at[i].add(step).at[j].add(-step)
        grad = grad + step * (kernel[i] - kernel[j])
        return (alpha, grad, *select(alpha, grad), it + 1)

    init = (alpha0, grad0, *select(alpha0, grad0), jnp.int32(0))
    alpha, grad, _, _, gap, n_iter = jax.lax.while_loop(cond, body, init)
    return alpha, jnp.maximum(gap, 0.0), n_iter


def _offset(alpha, grad, upper):
    """rho: mean G over free coefficients, else the middle of the feasible interval."""
    free = (alpha > upper * 1e-6) & (alpha < upper * (1.0 - 1e-6))
    n_free = free.sum()
    mean_free = jnp.sum(jnp.where(free, grad, 0.0)) / jnp.maximum(n_free, 1)
    at_upper = jnp.max(jnp.where((alpha >= upper * (1.0 - 1e-6)) & (upper > 0), grad, -jnp.inf))
    at_zero = jnp.min(jnp.where((alpha <= upper * 1e-6) & (upper > 0), grad, jnp.inf))
    middle = 0.5 * (jnp.where(jnp.isfinite(at_upper), at_upper, at_zero)
                    + jnp.where(jnp.isfinite(at_zero), at_zero, at_upper))
    return jnp.where(n_free > 0, mean_free, middle)


def fit(key: jax.Array, x: jax.Array, *, nu: float = 0.5, gamma: Union[str, float] = "scale",
        max_samples: int = 1024, mask: Optional[jax.Array] = None, max_iter: int = 100_000,
        tol: float = 1e-3) -> OCSVMParams:
    """Fits a one-class SVM on up to `max_samples` rows of `x` drawn without replacement.

    Args:
        key: PRNG key (used for the subsample).
        x: [N, F] data.
        nu: upper bound on the fraction of training errors, in (0, 1] (traceable).
        gamma: "scale" (1 / (F * var(x)), as scikit-learn) or a positive float.
        max_samples: m, the static number of rows the dual is solved on.
        mask: optional [N] bool of valid rows.
        max_iter, tol: solver budget and relative KKT tolerance.
    """
    if isinstance(nu, (int, float)) and not 0.0 < nu <= 1.0:
        raise ValueError(f"nu must be in (0, 1]; got {nu!r}.")
    if isinstance(gamma, str) and gamma != "scale":
        raise ValueError(f"gamma must be 'scale' or a positive float; got {gamma!r}.")
    if isinstance(gamma, (int, float)) and gamma <= 0:
        raise ValueError(f"gamma must be positive; got {gamma!r}.")
    if not isinstance(max_samples, int) or max_samples < 2:
        raise ValueError(f"max_samples must be an int >= 2; got {max_samples!r}.")
    x, valid = prepare(x, mask)
    scale_gamma = isinstance(gamma, str)
    return _fit(key, x, valid, jnp.asarray(nu, jnp.float32),
                jnp.asarray(0.0 if scale_gamma else gamma, jnp.float32), scale_gamma=scale_gamma,
                max_samples=max_samples, max_iter=max_iter, tol=tol)


@functools.partial(jax.jit, static_argnames=("scale_gamma", "max_samples", "max_iter", "tol"))
def _fit(key, x, valid, nu, gamma, *, scale_gamma: bool, max_samples: int, max_iter: int,
         tol: float) -> OCSVMParams:
    n_rows, n_features = x.shape
    m = min(max_samples, n_rows)
    idx, drawn_valid = draw_subsample(key, valid, m)
    support = x[idx]
    n_valid = drawn_valid.sum()
    if scale_gamma:
        w = drawn_valid[:, None].astype(jnp.float32)
        mean = jnp.sum(support * w) / (n_valid * n_features)
        var = jnp.sum(w * (support - mean) ** 2) / (n_valid * n_features)
        gamma = 1.0 / (n_features * jnp.maximum(var, 1e-12))
    kernel = rbf_kernel(support, support, gamma)
    upper = jnp.minimum(jnp.where(drawn_valid, 1.0 / (nu * n_valid), 0.0), 1.0)
    alpha, gap, n_iter = solve_dual(kernel, upper, max_iter=max_iter, tol=tol)
    rho = _offset(alpha, kernel @ alpha, upper)
    return OCSVMParams(support, alpha, rho, gamma, gap, n_iter)


@jax.jit
def decision_function(params: OCSVMParams, x: jax.Array) -> jax.Array:
    """g(x) - rho, [...]; positive inside the learned support, as scikit-learn's."""
    x = jnp.asarray(x, jnp.float32)
    flat = x.reshape(-1, x.shape[-1])
    g = rbf_kernel(flat, params.support, params.gamma) @ params.alpha
    return (g - params.rho).reshape(x.shape[:-1])


def score(params: OCSVMParams, x: jax.Array) -> jax.Array:
    """Anomaly degree A(x) = 2^(-g(x) / rho) in (0, 1], [...]; higher is more anomalous (1 where g underflows)."""
    f = decision_function(params, x)
    return jnp.exp2(-(f + params.rho) / jnp.maximum(params.rho, 1e-12))
