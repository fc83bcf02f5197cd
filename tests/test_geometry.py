"""Transforms of every kind: components round-trip, composition keeps the kind, membership."""

import numpy as np
import pytest

from stabflow import (AffineTransform, RigidTransform, SimilarityTransform, Transform,
                      TranslationTransform)
from stabflow.geometry import KINDS

EXAMPLES = {
    TranslationTransform: TranslationTransform(translation=(3.0, -2.0)),
    RigidTransform: RigidTransform(rotation=0.3, translation=(3.0, -2.0)),
    SimilarityTransform: SimilarityTransform(scale=1.1, rotation=-0.2, translation=(1.0, 4.0)),
    AffineTransform: AffineTransform(scale=0.9, rotation=0.1, aspect=1.05, shear=0.03,
                                     translation=(-5.0, 2.0)),
    Transform: Transform([[1.02, 0.05, 4.0], [-0.03, 0.98, -1.0], [2e-4, -1e-4, 1.0]]),
}


@pytest.mark.parametrize("kind", list(EXAMPLES))
def test_components_round_trip_and_name_the_vector(kind):
    transform = EXAMPLES[kind]
    assert len(transform.vector) == len(kind.components)
    np.testing.assert_allclose(kind.from_vector(transform.vector).params, transform.params,
                               atol=1e-12)
    np.testing.assert_allclose(kind.from_params(transform.params).params, transform.params,
                               atol=1e-12)
    np.testing.assert_allclose((transform.inverse @ transform).params, np.eye(3), atol=1e-12)
    assert type(transform.inverse) is kind and kind.contains(transform.params)


def test_points_map_as_the_matrix_says_and_residuals_measure_them():
    points = np.array([[0.0, 0.0], [10.0, 5.0], [-20.0, 7.0]])
    for transform in EXAMPLES.values():
        homogeneous = np.column_stack([points, np.ones(3)]) @ transform.params.T
        expected = homogeneous[:, :2] / homogeneous[:, 2:]
        np.testing.assert_allclose(transform(points), expected)
        np.testing.assert_allclose(transform.residuals(points, expected), 0, atol=1e-12)


def test_rigid_components_are_x_y_theta():
    rigid = RigidTransform(rotation=np.radians(5), translation=(2.0, 1.0))
    assert RigidTransform.components == ("x", "y", "theta")
    np.testing.assert_allclose(rigid.vector, [2.0, 1.0, np.radians(5)])
    assert rigid.theta == pytest.approx(np.radians(5))
    # a point on +x turns towards +y (clockwise on screen, y down)
    assert RigidTransform(rotation=np.pi / 2)([[1.0, 0.0]])[0] == pytest.approx([0.0, 1.0])


def test_composition_takes_the_more_general_kind():
    kinds = list(EXAMPLES)
    for a in kinds:
        for b in kinds:
            product = EXAMPLES[a] @ EXAMPLES[b]
            expected = a if a.generality >= b.generality else b
            assert type(product) is expected
            np.testing.assert_allclose(product.params / product.params[2, 2],
                                       (EXAMPLES[a].params @ EXAMPLES[b].params) /
                                       (EXAMPLES[a].params @ EXAMPLES[b].params)[2, 2],
                                       atol=1e-12)
    assert list(KINDS) == ["translation", "rigid", "similarity", "affine", "homography"]


def test_membership_tells_kinds_apart():
    assert not RigidTransform.contains(EXAMPLES[SimilarityTransform].params)
    assert not SimilarityTransform.contains(EXAMPLES[AffineTransform].params)
    assert not AffineTransform.contains(EXAMPLES[Transform].params)
    assert not TranslationTransform.contains(EXAMPLES[RigidTransform].params)
    assert all(kind.contains(np.eye(3)) for kind in EXAMPLES)
    assert not Transform.contains(np.full((3, 3), np.nan))


def test_pixel_matrices_are_affine_only_for_affine_kinds():
    assert EXAMPLES[AffineTransform].is_affine and not EXAMPLES[Transform].is_affine
    # a pure shift moves every pixel by the shift, in chroma planes by half of it
    matrix = TranslationTransform(translation=(4.0, 2.0)).to_pixels(160, 120, 0.5, 0.5)
    np.testing.assert_allclose(matrix @ [10, 10, 1], [12, 11, 1])


def test_area_inside_a_rectangle_is_exact_even_on_shared_edges():
    from stabflow.geometry import area_inside

    frame = [[0, 0], [160, 0], [160, 120], [0, 120]]
    assert area_inside(frame, 160, 120) == pytest.approx(160 * 120)  # coincident edges
    assert area_inside(np.array(frame)[::-1], 160, 120) == pytest.approx(160 * 120)
    shifted = np.array(frame, float) + [20, 0]
    assert area_inside(shifted, 160, 120) == pytest.approx(140 * 120)
    assert area_inside(np.array(frame, float) + [500, 0], 160, 120) == 0.0
    diamond = [[80, -20], [180, 60], [80, 140], [-20, 60]]
    assert 0 < area_inside(diamond, 160, 120) < 160 * 120
