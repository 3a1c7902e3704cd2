import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import spearmanr
from sklearn.ensemble import IsolationForest
from sklearn.metrics import roc_auc_score

from agpo_jax.detectors import iforest
from conftest import anomaly_datasets

SEEDS = 5


@pytest.fixture(scope="module")
def datasets():
    return anomaly_datasets()


def test_average_path_length_matches_closed_form():
    # c(n) = 2 H(n-1) - 2 (n-1)/n, H(k) = sum_{i<=k} 1/i; c(1) = 0, c(2) = 1.
    for n in [1, 2, 3, 4, 10, 256, 1000]:
        if n == 1:
            expected = 0.0
        else:
            harmonic = sum(1.0 / i for i in range(1, n))
            expected = 2.0 * harmonic - 2.0 * (n - 1) / n
        assert float(iforest.average_path_length(n)) == pytest.approx(expected, rel=1e-5, abs=1e-6)
    assert float(iforest.average_path_length(0)) == 0.0
    assert float(iforest.average_path_length(2)) == 1.0


@pytest.mark.slow
def test_auc_matches_sklearn(datasets):
    fit_many = jax.jit(jax.vmap(lambda k, x: iforest.fit(k, x, n_trees=100), in_axes=(0, None)))
    score_many = jax.jit(jax.vmap(iforest.score, in_axes=(0, None)))
    for name, x, y in datasets:
        keys = jax.random.split(jax.random.PRNGKey(0), SEEDS)
        ours = np.asarray(score_many(fit_many(keys, jnp.asarray(x)), jnp.asarray(x)))
        ours_auc = np.mean([roc_auc_score(y, s) for s in ours])
        ref_auc = np.mean([
            roc_auc_score(y, -IsolationForest(n_estimators=100, random_state=s).fit(x).score_samples(x))
            for s in range(SEEDS)])
        assert abs(ours_auc - ref_auc) <= 0.01, (name, ours_auc, ref_auc)


def test_scores_rank_like_sklearn_at_500_trees(datasets):
    name, x, _ = datasets[0]
    params = iforest.fit(jax.random.PRNGKey(1), x, n_trees=500)
    ours = np.asarray(iforest.score(params, x))
    ref = -IsolationForest(n_estimators=500, random_state=0).fit(x).score_samples(x)
    assert spearmanr(ours, ref)[0] >= 0.9
    # Same scale too: scikit-learn's score_samples is -2^(-E[h]/c(psi)).
    assert abs(ours.mean() - ref.mean()) < 0.02
    assert np.abs(ours - ref).max() < 0.05


def test_stopping_nodes_count_like_reference():
    # Duplicated rows can never be split; with all rows equal every tree is one
    # leaf of size psi, so h = c(psi) and s = 2^-1 exactly.
    x = np.ones((300, 3), np.float32)
    params = iforest.fit(jax.random.PRNGKey(0), x, n_trees=10)
    np.testing.assert_allclose(np.asarray(iforest.score(params, x)), 0.5, rtol=1e-6)
    ref = -IsolationForest(n_estimators=10, random_state=0).fit(x).score_samples(x)
    np.testing.assert_allclose(ref, 0.5, rtol=1e-6)
    # A constant feature is never chosen: the varying one alone isolates the outlier.
    x = np.zeros((64, 2), np.float32)
    x[:, 1] = np.r_[np.zeros(63), 10.0]
    scores = np.asarray(iforest.score(iforest.fit(jax.random.PRNGKey(0), x, n_trees=50), x))
    assert scores[-1] > scores[:-1].max()
    # The outlier is cut off at the root in every tree: h = 1 + c(1) = 1.
    p = iforest.fit(jax.random.PRNGKey(0), x, n_trees=50)
    np.testing.assert_allclose(np.asarray(iforest.mean_path_length(p, x[-1:])), 1.0)


@pytest.mark.slow
def test_masked_fit_matches_fit_on_valid_rows():
    rng = np.random.default_rng(0)
    valid_rows = rng.normal(size=(150, 4)).astype(np.float32)
    junk = rng.normal(50.0, 1.0, size=(350, 4)).astype(np.float32)  # would dominate if sampled
    buffer = np.concatenate([valid_rows, junk])
    mask = np.r_[np.ones(150, bool), np.zeros(350, bool)]
    probe = rng.normal(size=(200, 4)).astype(np.float32) * 2
    keys = jax.random.split(jax.random.PRNGKey(3), 20)
    masked = jax.vmap(lambda k: iforest.score(iforest.fit(k, buffer, mask=mask), probe))(keys)
    alone = jax.vmap(lambda k: iforest.score(iforest.fit(k, valid_rows), probe))(keys)
    # psi falls to the 150 valid rows, in c(psi) too.
    p = iforest.fit(keys[0], buffer, mask=mask)
    assert float(p.c_psi) == pytest.approx(float(iforest.average_path_length(150)))
    # Same distribution: means over 20 fits agree closely, and per-point ranks agree.
    np.testing.assert_allclose(np.asarray(masked).mean(0), np.asarray(alone).mean(0), atol=0.02)
    assert spearmanr(np.asarray(masked).mean(0), np.asarray(alone).mean(0))[0] > 0.95


def test_jit_vmap_scan_agree():
    x = jax.random.normal(jax.random.PRNGKey(0), (300, 3))
    key = jax.random.PRNGKey(7)
    eager = iforest.score(iforest.fit(key, x, n_trees=20), x)
    jitted = jax.jit(lambda k: iforest.score(iforest.fit(k, x, n_trees=20), x))(key)
    np.testing.assert_allclose(np.asarray(eager), np.asarray(jitted), rtol=1e-6)
    keys = jax.random.split(key, 3)
    vmapped = jax.vmap(lambda k: iforest.score(iforest.fit(k, x, n_trees=20), x))(keys)
    for i in range(3):
        single = iforest.score(iforest.fit(keys[i], x, n_trees=20), x)
        np.testing.assert_allclose(np.asarray(vmapped[i]), np.asarray(single), rtol=1e-6)

    def refit(params, k):
        params = iforest.fit(k, x, n_trees=20)
        return params, iforest.score(params, x[:5])

    init = iforest.fit(key, x, n_trees=20)
    _, scanned = jax.lax.scan(refit, init, keys)
    np.testing.assert_allclose(np.asarray(scanned[1]), np.asarray(vmapped[1][:5]), rtol=1e-6)


def test_make_binds_fit_settings_and_names_an_unknown_detector():
    from agpo_jax import detectors

    x = jax.random.normal(jax.random.PRNGKey(0), (200, 3))
    det = detectors.make("iforest", n_trees=10)
    params = det.fit(jax.random.PRNGKey(1), x)
    assert params.feature.shape[0] == 10
    np.testing.assert_allclose(np.asarray(det.score(params, x)),
                               np.asarray(iforest.score(params, x)), rtol=1e-6)
    svm = detectors.make("ocsvm", max_samples=64)
    assert svm.score(svm.fit(jax.random.PRNGKey(1), x), x).shape == (200,)
    with pytest.raises(ValueError, match="unknown detector 'lof'"):
        detectors.make("lof")


def test_score_keeps_leading_shape():
    x = jax.random.normal(jax.random.PRNGKey(0), (100, 3))
    params = iforest.fit(jax.random.PRNGKey(1), x, n_trees=10)
    assert iforest.score(params, x.reshape(4, 25, 3)).shape == (4, 25)


@pytest.mark.parametrize("bad, message", [
    (np.array([[0.0, np.nan], [1.0, 2.0]]), "NaN"),
    (np.array([[0.0, np.inf], [1.0, 2.0]]), "inf"),
    (np.zeros(5), "2-D"),
    (np.zeros((0, 3)), "zero rows"),
])
def test_bad_data_is_named(bad, message):
    with pytest.raises(ValueError, match=message):
        iforest.fit(jax.random.PRNGKey(0), bad)


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="sample_size"):
        iforest.fit(jax.random.PRNGKey(0), np.zeros((10, 2)), sample_size=1)
    with pytest.raises(ValueError, match="mask marks no row"):
        iforest.fit(jax.random.PRNGKey(0), np.zeros((10, 2)), mask=np.zeros(10, bool))
