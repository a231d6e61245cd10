"""ClosedLine: resampling, geometry, and the projection against known answers and brute force."""

import numpy as np
import pytest

from f1tenth_mj.line import ClosedLine, PeriodicTable

RADIUS = 5.0


def _circle(radius=RADIUS, count=400, clockwise=False):
    angle = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    if clockwise:
        angle = -angle
    return radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)


@pytest.fixture(scope="module")
def circle():
    return ClosedLine(_circle(), spacing=0.1)


@pytest.fixture(scope="module")
def pinched():
    """A long loop whose two sides come within a few decimetres of each other in three places."""
    t = np.linspace(0.0, 2.0 * np.pi, 900, endpoint=False)
    return ClosedLine(np.stack([20.0 * np.cos(t), 3.0 * np.sin(t) * (1.0 + 0.9 * np.cos(3.0 * t))], axis=1),
                      spacing=0.1)


def _brute_force(line, points):
    """Distance from each point to the nearest segment of the closed polyline, over all segments."""
    a = line.xy[None]
    d = np.roll(line.xy, -1, axis=0)[None] - a
    rel = points[:, None] - a
    t = np.clip(np.sum(rel * d, axis=-1) / np.sum(d * d, axis=-1), 0.0, 1.0)
    return np.linalg.norm(rel - t[..., None] * d, axis=-1).min(axis=1)


def test_circle_geometry(circle):
    assert circle.length == pytest.approx(2.0 * np.pi * RADIUS, rel=1e-4)
    assert len(circle) == round(circle.length / 0.1)
    np.testing.assert_allclose(np.diff(circle.s), circle.length / len(circle), rtol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(circle.xy, axis=1), RADIUS, atol=1e-6)
    np.testing.assert_allclose(circle.curvature, 1.0 / RADIUS, rtol=1e-3)
    # Counter-clockwise: the left normal points at the centre.
    np.testing.assert_allclose(circle.normals, -circle.xy / RADIUS, atol=1e-6)
    tangent = np.stack([np.cos(circle.heading), np.sin(circle.heading)], axis=1)
    np.testing.assert_allclose(np.sum(tangent * circle.xy, axis=1), 0.0, atol=1e-6)
    assert circle.s[0] == 0.0 and np.allclose(circle.xy[0], [RADIUS, 0.0])


def test_clockwise_circle_turns_right():
    line = ClosedLine(_circle(clockwise=True))
    np.testing.assert_allclose(line.curvature, -1.0 / RADIUS, rtol=1e-3)
    np.testing.assert_allclose(line.normals, line.xy / RADIUS, atol=1e-6)


def test_repeated_end_point_is_dropped():
    xy = _circle(count=100)
    a, b = ClosedLine(xy), ClosedLine(np.vstack([xy, xy[:1]]))
    assert len(a) == len(b) == 100
    np.testing.assert_allclose(a.xy, b.xy)


def test_interpolating_without_smoothing_keeps_even_points():
    xy = _circle(count=64)
    np.testing.assert_allclose(ClosedLine(xy).xy, xy, atol=1e-3)


def test_smoothing_removes_noise_but_keeps_the_shape():
    rng = np.random.default_rng(0)
    noisy = _circle(count=2000) + rng.normal(0.0, 0.02, (2000, 2))
    smooth = np.linalg.norm(ClosedLine(noisy, spacing=0.1, smoothing=0.1).xy, axis=1) - RADIUS
    raw = np.linalg.norm(ClosedLine(noisy, spacing=0.1).xy, axis=1) - RADIUS
    assert abs(smooth.mean()) < 2e-3 and np.abs(smooth).max() < 0.03
    assert np.sqrt(np.mean(raw**2)) > 2.5 * np.sqrt(np.mean(smooth**2))


@pytest.mark.parametrize("offset", [-0.7, -0.3, 0.0, 0.25, 1.5])
def test_projection_of_known_points_on_a_circle(circle, offset):
    angle = np.linspace(0.05, 2.0 * np.pi - 0.05, 37)
    # Left of a counter-clockwise circle is inside it.
    points = (RADIUS - offset) * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    found = circle.project(points)
    # Arc length along the polyline: off the line, each chord maps slightly unevenly (offset x chord angle).
    scale = circle.length / (2.0 * np.pi)
    np.testing.assert_allclose(found.s, angle * scale, atol=2e-3 + 0.01 * abs(offset))
    np.testing.assert_allclose(found.offset, offset, atol=3e-4)  # chords sag 0.25 mm inside the circle
    np.testing.assert_allclose(np.cos(found.heading - angle - np.pi / 2), 1.0, atol=1e-5)
    for k in (0, 12, 36):
        single = circle.project(points[k])
        assert isinstance(single.s, float) and isinstance(single.offset, float)
        assert single == pytest.approx((found.s[k], found.offset[k], found.heading[k]))


@pytest.mark.parametrize("angle", [1e-4, -1e-4, 0.03, -0.03])
def test_projection_across_the_seam(circle, angle):
    point = (RADIUS + 0.2) * np.array([np.cos(angle), np.sin(angle)])
    s = circle.project(point).s
    expected = (angle * circle.length / (2.0 * np.pi)) % circle.length
    gap = abs(s - expected)
    assert min(gap, circle.length - gap) < 2e-3
    assert 0.0 <= s < circle.length
    batch = circle.project(point[None]).s[0]
    assert min(abs(batch - s), circle.length - abs(batch - s)) < 1e-9


def test_single_and_batch_agree_with_brute_force(pinched):
    rng = np.random.default_rng(1)
    points = rng.uniform(pinched.xy.min(axis=0) - 3.0, pinched.xy.max(axis=0) + 3.0, (1500, 2))
    batch = pinched.project(points)
    np.testing.assert_allclose(np.abs(batch.offset), _brute_force(pinched, points), atol=1e-9)
    singles = np.array([pinched.project(p) for p in points])
    np.testing.assert_allclose(singles[:, 1], batch.offset, atol=1e-9)
    gap = np.abs(singles[:, 0] - batch.s)
    np.testing.assert_allclose(np.minimum(gap, pinched.length - gap), 0.0, atol=1e-9)
    np.testing.assert_allclose(singles[:, 2], batch.heading, atol=1e-9)



def test_a_repeated_point_s_kept_projection_gives_way_to_the_next_point(pinched):
    """The single-point projection keeps the last point's: the same point again gets it, the next point its own."""
    rng = np.random.default_rng(2)
    points = rng.uniform(pinched.xy.min(axis=0), pinched.xy.max(axis=0), (50, 2))
    for a, b in zip(points[:-1], points[1:]):
        first = pinched.project(a)
        assert pinched.project(a) == first
        np.testing.assert_allclose(pinched.project(b), [v[0] for v in pinched.project(b[None])], atol=1e-9)

def test_point_at_and_heading_at_wrap_and_invert_the_projection(pinched):
    s = np.linspace(-pinched.length, 2.0 * pinched.length, 301)
    points = pinched.point_at(s)
    np.testing.assert_allclose(points, pinched.point_at(s % pinched.length), atol=1e-9)
    found = pinched.project(points)
    gap = np.abs(found.s - s % pinched.length)
    np.testing.assert_allclose(np.minimum(gap, pinched.length - gap), 0.0, atol=1e-7)
    np.testing.assert_allclose(found.offset, 0.0, atol=1e-9)
    np.testing.assert_allclose(pinched.heading_at(s), found.heading, atol=1e-9)
    np.testing.assert_allclose(pinched.point_at(pinched.s[7]), pinched.xy[7])
    assert pinched.heading_at(pinched.s[7]) == pytest.approx(pinched.heading[7])


@pytest.mark.parametrize("xy, kwargs, message", [
    (np.zeros((10, 3)), {}, "shape"),
    (_circle(count=3), {}, "at least 4"),
    (np.vstack([_circle(count=9), [[np.nan, 0.0]]]), {}, "finite"),
    (_circle(), {"spacing": 0.0}, "spacing"),
    (_circle(), {"smoothing": -1.0}, "smoothing"),
])
def test_bad_lines_are_refused(xy, kwargs, message):
    with pytest.raises(ValueError, match=message):
        ClosedLine(xy, **kwargs)


def test_bad_points_are_refused(circle):
    with pytest.raises(ValueError, match="shape"):
        circle.project(np.zeros((4, 3)))


def test_periodic_table_is_numpys_periodic_interpolation_to_the_last_bit():
    rng = np.random.default_rng(0)
    s = np.sort(rng.uniform(0.0, 30.0, 200))
    values = rng.normal(size=200)
    table = PeriodicTable(s, values, 30.0)
    at = np.concatenate([rng.uniform(-70.0, 100.0, 5000), s, [0.0, 30.0, -30.0, 1e6]])
    np.testing.assert_array_equal(table(at), np.interp(at, s, values, period=30.0))
    assert table(12.5) == np.interp(12.5, s, values, period=30.0)
