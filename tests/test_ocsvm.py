import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.metrics import roc_auc_score
from sklearn.svm import OneClassSVM

from agpo_jax.detectors import ocsvm
from conftest import anomaly_datasets

SEEDS = 5


def test_auc_matches_sklearn():
    for name, x, y in anomaly_datasets():
        for nu in (0.1, 0.5):
            keys = jax.random.split(jax.random.PRNGKey(0), SEEDS)
            fit = jax.jit(jax.vmap(lambda k, x: ocsvm.fit(k, x, nu=nu), in_axes=(0, None)))
            params = fit(keys, jnp.asarray(x))
            assert float(params.gap.max()) <= 1e-3, (name, nu, params.gap)
            scores = np.asarray(jax.vmap(ocsvm.score, in_axes=(0, None))(params, jnp.asarray(x)))
            ours = np.mean([roc_auc_score(y, s) for s in scores])
            ref = roc_auc_score(y, -OneClassSVM(nu=nu, gamma="scale").fit(x).decision_function(x))
            assert abs(ours - ref) <= 0.02, (name, nu, ours, ref)


def test_solver_converges_to_libsvm_optimum():
    name, x, _ = anomaly_datasets()[0]
    nu = 0.2
    params = ocsvm.fit(jax.random.PRNGKey(0), x, nu=nu)
    assert int(params.n_iter) < 100_000 and float(params.gap) <= 1e-3
    reference = OneClassSVM(nu=nu, gamma="scale", tol=1e-6).fit(x)
    n = len(x)
    alpha_ref = np.zeros(n)
    alpha_ref[reference.support_] = reference.dual_coef_[0] / (nu * n)  # libsvm scale -> ours
    kernel_ref = np.asarray(ocsvm.rbf_kernel(x, x, params.gamma), np.float64)
    kernel_ours = np.asarray(ocsvm.rbf_kernel(params.support, params.support, params.gamma), np.float64)
    alpha = np.asarray(params.alpha, np.float64)
    objective_ours = 0.5 * alpha @ kernel_ours @ alpha
    objective_ref = 0.5 * alpha_ref @ kernel_ref @ alpha_ref
    assert objective_ours == pytest.approx(objective_ref, rel=2e-3)
    assert alpha.sum() == pytest.approx(1.0, abs=1e-5)
    assert alpha.min() >= 0 and alpha.max() <= 1 / (nu * n) * (1 + 1e-5)
    assert float(params.rho) == pytest.approx(float(-reference.intercept_[0] / (nu * n)), rel=5e-3)
    # gamma="scale" is 1 / (F var(x)) as in scikit-learn.
    assert float(params.gamma) == pytest.approx(1.0 / (x.shape[1] * x.var()), rel=1e-4)


def test_score_map_is_monotone_and_in_unit_interval():
    x = jax.random.normal(jax.random.PRNGKey(0), (400, 2))
    params = ocsvm.fit(jax.random.PRNGKey(1), x, nu=0.3)
    probe = jax.random.normal(jax.random.PRNGKey(2), (500, 2)) * 3
    decision = np.asarray(ocsvm.decision_function(params, probe))
    anomaly = np.asarray(ocsvm.score(params, probe))
    order = np.argsort(decision)
    assert np.all(np.diff(anomaly[order]) <= 1e-7)  # higher decision -> lower anomaly
    # 0.5 on the boundary, below inside, above outside.
    assert np.all(anomaly[decision > 1e-4] < 0.5) and np.all(anomaly[decision < -1e-4] > 0.5)


def test_mask_removes_rows_and_subsample_size():
    rng = np.random.default_rng(0)
    good = rng.normal(size=(100, 3)).astype(np.float32)
    junk = rng.normal(30, 1, size=(100, 3)).astype(np.float32)
    buffer = np.concatenate([good, junk])
    mask = np.r_[np.ones(100, bool), np.zeros(100, bool)]
    params = ocsvm.fit(jax.random.PRNGKey(0), buffer, mask=mask, max_samples=64)
    assert params.support.shape == (64, 3)
    junk_weight = np.asarray(params.alpha)[np.asarray(params.support)[:, 0] > 10].sum()
    assert junk_weight == 0.0
    # Fewer valid rows than max_samples: only the valid ones carry weight.
    params = ocsvm.fit(jax.random.PRNGKey(0), buffer, mask=mask, max_samples=150)
    support = np.asarray(params.support)
    assert np.asarray(params.alpha)[support[:, 0] > 10].sum() == 0.0
    assert np.asarray(ocsvm.score(params, good)).mean() < np.asarray(ocsvm.score(params, junk)).mean()


def test_jit_matches_eager():
    x = jax.random.normal(jax.random.PRNGKey(0), (200, 3))
    eager = ocsvm.score(ocsvm.fit(jax.random.PRNGKey(1), x), x)
    jitted = jax.jit(lambda k: ocsvm.score(ocsvm.fit(k, x), x))(jax.random.PRNGKey(1))
    np.testing.assert_allclose(np.asarray(eager), np.asarray(jitted), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kwargs, message", [
    (dict(nu=0.0), "nu must be in"),
    (dict(gamma="auto"), "gamma must be 'scale'"),
    (dict(gamma=-1.0), "gamma must be positive"),
])
def test_bad_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ocsvm.fit(jax.random.PRNGKey(0), np.zeros((10, 2)), **kwargs)


def test_bad_data_is_named():
    with pytest.raises(ValueError, match="NaN"):
        ocsvm.fit(jax.random.PRNGKey(0), np.array([[np.nan, 1.0], [0.0, 0.0]]))
