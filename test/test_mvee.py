"""Khachiyan MVEE: coverage after rescaling, tightness, degenerate clusters (no rclpy)."""
from ellipsoid_perception.config import MveeConfig
from ellipsoid_perception.geometry import Ellipse
from ellipsoid_perception.khachiyan import khachiyan, khachiyan_batch
from ellipsoid_perception.mvee import mvee, mvee_many
import numpy as np
import pytest


CONFIGS = {
    'default': MveeConfig(),
    'qhull': MveeConfig(hull_directions=0),
    'reference': MveeConfig(on_hull=False, variant='plain'),
}


def random_cloud(rng: np.random.Generator) -> np.ndarray:
    """Return a seeded random cluster: Gaussian, uniform box or noisy ring, random pose."""
    n = int(rng.integers(3, 400))
    kind = rng.integers(3)
    if kind == 0:
        local = rng.normal(size=(n, 2)) * [rng.uniform(0.1, 3), rng.uniform(0.01, 0.5)]
    elif kind == 1:
        local = rng.uniform(-1, 1, (n, 2)) * [rng.uniform(0.1, 3), rng.uniform(0.01, 0.5)]
    else:
        t = rng.uniform(0, 2 * np.pi, n)
        local = np.c_[2 * np.cos(t), 0.5 * np.sin(t)] + rng.normal(0, 0.02, (n, 2))
    angle = rng.uniform(0, np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return local @ rot.T + rng.uniform(-20, 20, 2)


def tight_area(points: np.ndarray) -> float:
    """Area of a near-exact MVEE (tiny tolerance, all hull vertices)."""
    return mvee(points, MveeConfig(tolerance=1e-7, max_iter=200000, hull_directions=0)).area


@pytest.mark.parametrize('name', CONFIGS)
def test_covers_every_point_of_random_clouds(name):
    rng = np.random.default_rng(11)
    for _ in range(40):
        points = random_cloud(rng)
        ellipse = mvee(points, CONFIGS[name])
        assert ellipse.is_finite()
        assert ellipse.contains(points, tol=0.0).all()
        # Rescaled to touch: the farthest point is on the boundary (not needlessly big),
        # unless the minimum semi-axis made it larger.
        if ellipse.r1 > CONFIGS[name].min_semi_axis * 1.01:
            assert ellipse.level(points).max() == pytest.approx(1.0, abs=1e-9)


def test_plain_khachiyan_at_paper_tolerance_leaves_points_out():
    """Why the rescale exists: the raw tolerance-0.05 ellipse misses points."""
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(20):
        points = random_cloud(rng)
        offsets = points - points.mean(axis=0)
        centre, shape = khachiyan(offsets / np.abs(offsets).max(), 0.05, 1000, 'plain')
        unit = offsets / np.abs(offsets).max()
        levels = np.einsum('ni,ij,nj->n', unit - centre, shape, unit - centre)
        worst = max(worst, float(np.mean(levels > 1.0 + 1e-9)))
    assert worst > 0.01


@pytest.mark.parametrize('name', CONFIGS)
def test_area_close_to_optimum(name):
    rng = np.random.default_rng(2)
    ratios = []
    for _ in range(15):
        points = random_cloud(rng)
        ratios.append(mvee(points, CONFIGS[name]).area / tight_area(points))
    assert min(ratios) >= 1.0 - 1e-6          # cannot beat the optimum (it covers everything)
    # 'away-steps' guarantees (1 + tol)^(3/2) = 1.076; plain Khachiyan has no bound (~15 %).
    assert max(ratios) <= (1.0767 if name != 'reference' else 1.25)


def test_batch_equals_single():
    rng = np.random.default_rng(4)
    sets = []
    for _ in range(5):
        points = random_cloud(rng)
        sets.append((points - points.mean(0)) / np.abs(points - points.mean(0)).max())
    for variant in ('plain', 'away-steps'):
        batch = khachiyan_batch(sets, 0.05, 1000, variant)
        for points, (centre, shape) in zip(sets, batch):
            single_centre, single_shape = khachiyan(points, 0.05, 1000, variant)
            np.testing.assert_allclose(centre, single_centre, atol=1e-12)
            np.testing.assert_allclose(shape, single_shape, rtol=1e-9)
    many = mvee_many([s * 3 + 7 for s in sets])
    assert many == [mvee(s * 3 + 7) for s in sets]


@pytest.mark.parametrize('points', [
    [[1.0, 2.0]],
    [[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]],
    [[0.0, 0.0], [3.0, 4.0]],
    [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [5.0, 5.0]],
    [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]],
    [[1e6, 1e6], [1e6 + 1.0, 1e6], [1e6, 1e6 + 0.5], [1e6 + 0.3, 1e6 + 0.2]],
    [[1e6, -1e6], [1e6 + 2.0, -1e6 + 1e-7], [1e6 + 1.0, -1e6 - 1e-7]],
    [[0.0, 0.0], [1.0, 1e-9], [2.0, -1e-9], [3.0, 0.0]],
    [[0.0, 0.0], [np.nan, 1.0], [1.0, 1.0], [np.inf, 0.0], [0.0, 1.0]],
], ids=['one', 'duplicates', 'two', 'collinear', 'collinear-dup', 'huge', 'huge-thin',
        'near-collinear', 'nonfinite-rows'])
def test_degenerate_clusters(points):
    points = np.asarray(points, dtype=float)
    config = MveeConfig()
    finite = points[np.all(np.isfinite(points), axis=1)]
    for cfg in CONFIGS.values():
        ellipse = mvee(points, cfg)
        assert ellipse.is_finite()
        assert ellipse.r1 >= config.min_semi_axis * (1 - 1e-9)
        assert ellipse.r1 <= ellipse.r2 and 0.0 <= ellipse.theta < np.pi
        assert ellipse.contains(finite).all()


def test_collinear_cluster_is_thin_along_the_line():
    points = np.c_[np.linspace(0, 4, 9), np.linspace(0, 3, 9)]
    ellipse = mvee(points, MveeConfig(min_semi_axis=0.05))
    assert ellipse.r1 == pytest.approx(0.05)
    assert ellipse.r2 == pytest.approx(2.5)
    assert ellipse.theta == pytest.approx(np.arctan2(3, 4))
    assert (ellipse.cx, ellipse.cy) == (pytest.approx(2.0), pytest.approx(1.5))


def test_empty_cluster_is_an_error():
    with pytest.raises(ValueError):
        mvee(np.empty((0, 2)))
    with pytest.raises(ValueError):
        mvee([[np.nan, np.nan]])


def test_known_ellipse_recovered():
    truth = Ellipse(3.0, -1.0, 0.5, 2.0, 0.6)
    points = truth.boundary(200)
    ellipse = mvee(points, MveeConfig(tolerance=1e-6, max_iter=100000, hull_directions=0))
    assert ellipse.area == pytest.approx(truth.area, rel=1e-4)
    assert (ellipse.cx, ellipse.cy) == (pytest.approx(3.0, abs=1e-4),
                                        pytest.approx(-1.0, abs=1e-4))
    assert ellipse.theta == pytest.approx(0.6, abs=1e-3)
