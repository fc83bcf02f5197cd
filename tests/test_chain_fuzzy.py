import numpy as np
import pytest

from stabflow_plugins.fuzzy import FuzzyClusterer


def two_groups(rng, big=60, small=20):
    """A large group near 0 and a small one near 10 (1-D)."""
    values = np.concatenate([rng.normal(0.0, 0.3, big), rng.normal(10.0, 0.3, small)])
    return values[:, None], np.arange(big + small) < big


def test_membership_lies_in_unit_interval_and_follows_eq4():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(200, 2)) * [3.0, 1.0]
    result = FuzzyClusterer(k=5).cluster(values, np.ones(200))
    assert result.membership.shape == (200, 5)
    assert result.membership.min() >= 0.0 and result.membership.max() <= 1.0
    assert np.isclose(result.membership.min(), 0.0)  # the farthest value from any centroid
    # Eq. (4) scaled: 1 - M is the squared distance to the centroid over one common constant.
    dist2 = ((values - result.centroid) ** 2).sum(1)
    ratio = (1 - result.membership[:, result.best]) / dist2
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    assert 1 / ratio[0] >= dist2.max() - 1e-9


def test_eq5_majority_wins_with_equal_trust():
    values, big = two_groups(np.random.default_rng(1))
    result = FuzzyClusterer(k=2).cluster(values, np.ones(len(values)))
    assert abs(result.centroid[0]) < 1.0
    np.testing.assert_array_equal(result.members, big)


def test_eq5_trust_outweighs_numbers():
    values, big = two_groups(np.random.default_rng(1))
    trust = np.where(big, 1.0, 10.0)  # the small group has carried many estimates
    result = FuzzyClusterer(k=2).cluster(values, trust)
    assert abs(result.centroid[0] - 10.0) < 1.0
    np.testing.assert_array_equal(result.members, ~big)


def test_eq6_threshold_selects_representative_members():
    values = np.array([[0.0], [0.1], [0.5], [1.0], [10.0]])
    loose = FuzzyClusterer(k=2, threshold=0.5).cluster(values, np.ones(5))
    tight = FuzzyClusterer(k=2, threshold=0.9999).cluster(values, np.ones(5))
    np.testing.assert_array_equal(loose.members, [True, True, True, True, False])
    assert tight.members.sum() < loose.members.sum()
    np.testing.assert_array_equal(
        loose.members, loose.membership[:, loose.best] >= 0.5)


def test_same_seed_same_result_and_seed_is_used():
    values = np.random.default_rng(3).normal(size=(300, 2))
    trust = np.ones(300)
    a = FuzzyClusterer(k=6, seed=11).cluster(values, trust)
    b = FuzzyClusterer(k=6, seed=11).cluster(values, trust)
    np.testing.assert_array_equal(a.membership, b.membership)
    np.testing.assert_array_equal(a.members, b.members)
    others = [FuzzyClusterer(k=6, seed=s).cluster(values, trust).membership for s in range(5)]
    assert any(not np.array_equal(a.membership, m) for m in others)


@pytest.mark.parametrize("values", [np.empty((0, 1)), np.array([[0.3]]), np.array([[1.0], [2.0]]),
                                    np.full((50, 2), 4.0)])
def test_degenerate_inputs(values):
    result = FuzzyClusterer(k=4).cluster(values, np.ones(len(values)))
    assert result.members.shape == (len(values),)
    assert result.membership.shape[0] == len(values)
    if len(values):
        assert result.members.any()
        assert np.all((result.membership >= 0) & (result.membership <= 1))


def test_trust_increment_is_the_property():
    assert FuzzyClusterer(trust_increment=2.5).trust_increment == 2.5
