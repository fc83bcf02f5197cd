import numpy as np
import pytest

from stabflow.errors import ConfigError
from stabflow_plugins.fuzzy import FuzzyClusterer, distinct_rows


def two_groups(rng, big=60, small=20):
    """A large group near 0 and a small one near 10 (1-D)."""
    values = np.concatenate([rng.normal(0.0, 0.3, big), rng.normal(10.0, 0.3, small)])
    return values[:, None], np.arange(big + small) < big


def test_paper_membership_is_eq4_scaled_by_the_median_spread_and_capped():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(200, 2)) * [3.0, 1.0]
    result = FuzzyClusterer(k=5, membership="paper").cluster(values, np.ones(200))
    assert result.membership.shape == (200, 5)
    assert result.membership.min() >= 0.0 and result.membership.max() == 1.0
    # Eq. (4), 1/d², times s² = median ||x - median(x)||², wherever that is below 1.
    spread = np.median(((values - np.median(values, axis=0)) ** 2).sum(1))
    dist2 = ((values - result.centroid) ** 2).sum(1)
    np.testing.assert_allclose(result.membership[:, result.best], np.minimum(1, spread / dist2))


def test_linear_membership_scales_by_the_largest_distance():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(200, 2)) * [3.0, 1.0]
    result = FuzzyClusterer(k=5, membership="linear").cluster(values, np.ones(200))
    assert result.membership.min() >= 0.0 and result.membership.max() <= 1.0
    assert np.isclose(result.membership.min(), 0.0)  # the farthest value from any centroid
    dist2 = ((values - result.centroid) ** 2).sum(1)
    ratio = (1 - result.membership[:, result.best]) / dist2
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    assert 1 / ratio[0] >= dist2.max() - 1e-9


@pytest.mark.parametrize("membership", ["paper", "linear"])
def test_eq5_majority_wins_with_equal_trust(membership):
    values, big = two_groups(np.random.default_rng(1))
    result = FuzzyClusterer(k=2, membership=membership).cluster(values, np.ones(len(values)))
    assert abs(result.centroid[0]) < 1.0
    assert not result.members[~big].any() and result.members[big].mean() > 0.8


@pytest.mark.parametrize("membership", ["paper", "linear"])
def test_eq5_trust_outweighs_numbers(membership):
    values, big = two_groups(np.random.default_rng(1))
    trust = np.where(big, 1.0, 10.0)  # the small group has carried many estimates
    result = FuzzyClusterer(k=2, membership=membership).cluster(values, trust)
    assert abs(result.centroid[0] - 10.0) < 1.0
    assert not result.members[big].any() and result.members[~big].mean() > 0.8


def test_one_far_outlier_does_not_change_the_paper_members():
    """Three uniform groups (60 values near 0, 20 near ±10), and the same with a far outlier.
    The outlier takes a k-means centroid of its own (k-means++ seeds far values first), so it
    is given one more cluster; the groups keep their centroids."""
    rng = np.random.default_rng(2)
    values = np.concatenate([rng.uniform(-0.3, 0.3, 60), rng.uniform(9.7, 10.3, 20),
                             rng.uniform(-10.3, -9.7, 20)])[:, None]
    with_outlier = np.vstack([values, [[1000.0]]])
    trust = np.ones(len(with_outlier))
    clean = FuzzyClusterer(k=3, membership="paper").cluster(values, trust[:-1])
    spoilt = FuzzyClusterer(k=4, membership="paper").cluster(with_outlier, trust)
    assert clean.members[:60].all() and not clean.members[60:].any()
    np.testing.assert_array_equal(spoilt.members[:-1], clean.members)
    # linear: the outlier stretches max d², every membership nears 1 and eq. (5) picks the
    # centroid nearest the mean, which the outlier has dragged towards +10.
    clean = FuzzyClusterer(k=3, membership="linear").cluster(values, trust[:-1])
    spoilt = FuzzyClusterer(k=4, membership="linear").cluster(with_outlier, trust)
    assert abs(clean.centroid[0]) < 1.0 and abs(spoilt.centroid[0] - 10.0) < 1.0


def test_a_mismatched_orientation_does_not_widen_the_accepted_band():
    """β of a frame (degrees): the background near 0, an object turning by 6, one mismatch."""
    rng = np.random.default_rng(3)
    beta = np.concatenate([rng.normal(0.0, 0.5, 100), rng.normal(6.0, 0.5, 40), [120.0]])
    trust = np.ones(len(beta))
    accepted = FuzzyClusterer(membership="paper").cluster(beta[:, None], trust).members
    assert accepted[:100].mean() > 0.8 and not accepted[100:].any()
    assert np.ptp(beta[accepted]) < 3.0
    stretched = FuzzyClusterer(membership="linear").cluster(beta[:, None], trust).members
    assert stretched[100:140].all()  # linear: the band reaches the object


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


def test_the_threshold_defaults_to_the_one_tuned_for_the_membership():
    assert FuzzyClusterer()._threshold == 0.9 and FuzzyClusterer().props["membership"] == "linear"
    assert FuzzyClusterer(membership="paper")._threshold == 0.3
    assert FuzzyClusterer(membership="paper", threshold=0.5)._threshold == 0.5


@pytest.mark.parametrize("dims", [1, 2, 3])
def test_distinct_rows_are_numpys_unique_rows(dims):
    rng = np.random.default_rng(dims)
    for n in (0, 1, 7, 300):
        values = rng.integers(-3, 4, size=(n, dims)).astype(np.float64) / 2  # many repeats
        values[: n // 3] = rng.normal(size=(n // 3, dims))
        values[n // 2: n // 2 + 2] = -0.0  # -0.0 and 0.0 are one value
        assert np.array_equal(distinct_rows(values), np.unique(values, axis=0))


def test_eq4_as_printed_read_both_ways_on_hand_computed_distances():
    """Eq. (4), M = 1 - d² or M = 1/d², at squared distances 0, 0.25, 1 and 4 (units of the
    values: degrees of β, pixels of translation)."""
    from stabflow_plugins.fuzzy import inverse_membership, one_minus_membership

    dist2 = np.array([[0.0], [0.25], [1.0], [4.0]])
    np.testing.assert_allclose(one_minus_membership(None, dist2)[:, 0], [1.0, 0.75, 0.0, 0.0])
    np.testing.assert_allclose(inverse_membership(None, dist2)[:, 0], [1.0, 1.0, 1.0, 0.25])


def test_eq5_weighs_membership_by_trust_and_eq6_keeps_the_members_above_t():
    """Two clusters, three features: the two in cluster 0 have trust 1, the one in cluster 1
    trust 5, so eq. (5) picks cluster 1 (Σ M·T: 1 + 0.9 + 0.5 = 2.4 against 0.2 + 0.1 + 5 =
    5.3), and eq. (6) at t = 0.5 keeps its one member."""
    from stabflow_plugins.fuzzy import best_cluster, representatives

    membership = np.array([[1.0, 0.2], [0.9, 0.1], [0.1, 1.0]])
    trust = np.array([1.0, 1.0, 5.0])
    assert best_cluster(membership, trust) == 1
    np.testing.assert_array_equal(representatives(membership, 1, 0.5), [False, False, True])
    assert best_cluster(membership, np.ones(3)) == 0  # equal trust: the larger cluster


def test_the_printed_readings_measure_beta_in_degrees_unless_told_radians():
    """β of 1.0°, 1.2° and 5.0° (in radians, as the motion model gives them): in degrees the
    5° feature is no member of the 1.1° cluster; in radians every distance is below a unit, so
    it is (why degrees is the default)."""
    beta = np.radians([[1.0], [1.2], [5.0]])
    trust = np.array([1.0, 1.0, 1.0])
    for membership in ("one-minus", "inverse"):
        degrees = FuzzyClusterer(k=2, membership=membership).cluster(beta, trust)
        radians = FuzzyClusterer(k=2, membership=membership, angle_unit="radians").cluster(
            beta, trust)
        np.testing.assert_array_equal(degrees.members, [True, True, False])
        np.testing.assert_array_equal(radians.members, [True, True, True])


def test_translations_are_measured_in_pixels_by_the_printed_readings():
    """Offsets (px) of 0, 0.4 and 3 along x: the 3 px one is 2.8 px from the centroid of the
    others (0.2, 0), so 1 - d² and 1/d² both leave it out at t = 0.5."""
    offsets = np.array([[0.0, 0.0], [0.4, 0.0], [3.0, 0.0], [3.1, 0.0], [0.2, 0.0]])
    trust = np.array([2.0, 2.0, 1.0, 1.0, 2.0])
    for membership in ("one-minus", "inverse"):
        result = FuzzyClusterer(k=2, membership=membership).cluster(offsets, trust)
        np.testing.assert_array_equal(result.members, [True, True, False, False, True])


def test_angle_unit_without_a_printed_reading_is_refused():
    with pytest.raises(ConfigError, match="angle_unit: only applies to membership: one-minus or "
                                          "inverse"):
        FuzzyClusterer(membership="linear", angle_unit="radians")
