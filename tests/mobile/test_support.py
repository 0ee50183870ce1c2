"""Support polygons, the margins over every edge, and the base move of eq 21 generalised,
against hand computations and the spatial tilting moment."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import spatial
from coin_jax.mobile.support import (convex_hull, edge_axes, margin_shift, repositioning,
                                     stability, support_polygon, weight_margins)

SQUARE = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]  # (x, z), counter-clockwise
TOL = 1e-12  # kg m, m: hand computations in float64


def test_margins_of_weights_by_hand():
    """A 10 kg mass at the centre and 1 kg 1 m beyond the +x edge: over the +x edge the
    margin is 10 * 1 - 1 * 1 = 9 kg m, over the -x edge 10 + 3, over the z edges 11 each."""
    polygon = support_polygon(SQUARE)
    m = weight_margins(polygon, jnp.array([10.0, 1.0]), jnp.array([[0, 0.5, 0], [2.0, 0.3, 0]]))
    np.testing.assert_allclose(m, [11.0, 9.0, 11.0, 13.0], atol=TOL)  # edges -z, +x, +z, -x
    s = stability(m)
    assert float(s.minimum) == pytest.approx(9.0) and int(s.critical) == 1


def test_either_boundary_order_gives_the_same_margins():
    masses, points = jnp.array([3.0]), jnp.array([[0.3, 1.0, -0.2]])
    forward = weight_margins(support_polygon(SQUARE), masses, points)
    backward = weight_margins(support_polygon(SQUARE[::-1]), masses, points)
    np.testing.assert_allclose(np.sort(forward), np.sort(backward), atol=TOL)


@pytest.mark.parametrize("points, fragment", [
    ([[0, 0], [1, 0]], "at least three points"),
    ([[0, 0], [1, 1], [1, 0], [0, 1]], "not a strictly convex polygon"),  # a bow tie
    ([[0, 0], [1, 0], [2, 0]], "not a strictly convex polygon"),          # collinear
    ([[0, 0], [1, 0], [np.nan, 1]], "must be finite"),
    ("four", "expected [[x, z], ...]"),
])
def test_bad_polygons_are_one_line_errors(points, fragment):
    with pytest.raises(ValueError) as info:
        support_polygon(points, source="robot.json: support")
    assert str(info.value).startswith("robot.json: support:") and fragment in str(info.value)


def test_convex_hull_of_contacts_in_any_order():
    hull = convex_hull([[0, 0], [1, 1], [0.5, 0.2], [1, 0], [0, 1]])  # one point inside
    assert len(hull) == 4 and {tuple(p) for p in hull} == {(0, 0), (1, 0), (1, 1), (0, 1)}
    support_polygon(hull)  # boundary order: a valid polygon


def test_edge_axes_give_the_spatial_tilting_moment():
    """For a chain, minus `spatial.tilting_moment` about an edge's axis is that edge's margin of
    its weights (base and links): the two computations agree on random postures."""
    chain = spatial.spatial_presets()["turntable4"]
    chain = dataclasses.replace(chain, base_mass=jnp.asarray(30.0),
                                base_com=jnp.array([-0.1, 0.2, 0.05]))
    polygon = support_polygon([[-0.4, -0.3], [0.3, -0.25], [0.25, 0.3], [-0.35, 0.35]])
    axes = edge_axes(polygon)
    for q in np.random.default_rng(0).uniform(-np.pi, np.pi, (3, chain.n)):
        tilt = jax.vmap(lambda p, d: spatial.tilting_moment(chain, q, type(axes)(p, d)))(*axes)
        masses = jnp.concatenate([chain.base_mass[None], chain.link_masses])
        points = jnp.concatenate([chain.base_com[None], spatial.com_positions(chain, q)])
        np.testing.assert_allclose(-tilt, weight_margins(polygon, masses, points), atol=TOL)


def test_repositioning_restores_every_margin_with_the_smallest_move():
    """A load pulling down 1 m ahead of the +x edge: moving the base forward by d raises the
    +x margin by (load) d; the smallest move to delta_eta is along x. Checked against a brute
    force over a grid of moves."""
    polygon = support_polygon(SQUARE)
    force = jnp.array([0.0, -5.0, 0.0])
    margins = weight_margins(polygon, jnp.array([20.0, 5.0]), jnp.array([[0, 0.5, 0],
                                                                        [2.0, 0.3, 0.4]]))
    shift = margin_shift(force, polygon)
    d = np.asarray(repositioning(margins, shift, 18.0))
    after = np.asarray(margins + shift @ d)
    assert after.min() == pytest.approx(18.0, abs=1e-9)
    grid = np.stack(np.meshgrid(np.linspace(-2, 2, 401), np.linspace(-2, 2, 401)), -1).reshape(-1, 2)
    ok = np.all(np.asarray(margins)[None] + grid @ np.asarray(shift).T >= 18.0, 1)
    assert np.linalg.norm(d) <= np.linalg.norm(grid[ok], axis=1).min() + 1e-9
    # nothing to push against: no move restores a margin, d is NaN
    assert np.all(np.isnan(repositioning(margins, margin_shift(jnp.zeros(3), polygon), 50.0)))
