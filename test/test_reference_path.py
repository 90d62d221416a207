"""The carrot on a global path (ellipsoid_planner/reference_path.py): pure numpy, no ROS."""
from ellipsoid_planner.reference_path import ReferencePath, SEARCH_LOOKAHEADS
import numpy as np
from numpy.testing import assert_allclose
import pytest

STRAIGHT = np.array([[0.0, 0.0], [10.0, 0.0]])
L_SHAPE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]])
# A square loop that starts and ends at the origin, then goes on to (0, -3).
LOOP = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0], [0.0, 0.0], [0.0, -3.0]])


def test_on_a_straight_path_the_carrot_is_the_lookahead_beyond_the_nearest_point():
    path = ReferencePath(STRAIGHT)
    assert path.length == pytest.approx(10.0)
    assert_allclose(path.follow(np.array([1.0, 0.0]), 2.0), [3.0, 0.0])
    assert path.progress == pytest.approx(1.0) and not path.at_end
    assert_allclose(path.follow(np.array([4.5, 0.0]), 2.0), [6.5, 0.0])


def test_a_vehicle_off_the_path_gets_the_carrot_beyond_its_foot_point():
    path = ReferencePath(STRAIGHT)
    assert_allclose(path.follow(np.array([2.0, 3.0]), 2.0), [4.0, 0.0])
    assert path.progress == pytest.approx(2.0)


def test_a_far_vehicle_advances_the_search_window_by_window_per_period():
    path = ReferencePath(STRAIGHT)
    window = SEARCH_LOOKAHEADS * 1.0
    path.follow(np.array([7.0, 5.0]), 1.0)
    assert path.progress == pytest.approx(window)     # the window's end is the nearest
    for _ in range(5):
        path.follow(np.array([7.0, 5.0]), 1.0)
    assert path.progress == pytest.approx(7.0)        # ... until the foot point is inside


def test_the_l_shaped_path_turns_its_corner():
    path = ReferencePath(L_SHAPE)
    assert_allclose(path.follow(np.array([1.0, 0.0]), 2.0), [3.0, 0.0])
    assert_allclose(path.follow(np.array([3.0, 0.0]), 2.0), [4.0, 1.0])    # round the corner
    assert_allclose(path.follow(np.array([4.2, 2.0]), 2.0), [4.0, 4.0])    # clipped: the end
    assert path.at_end


def test_progress_never_goes_back():
    path = ReferencePath(STRAIGHT)
    for x in (2.0, 4.0, 5.0):
        path.follow(np.array([x, 0.0]), 1.0)
    assert_allclose(path.follow(np.array([1.0, 0.5]), 1.0), [6.0, 0.0])   # pushed back
    assert path.progress == pytest.approx(5.0)


def test_a_looping_path_is_followed_in_order():
    path = ReferencePath(LOOP)
    # At the start the vehicle is also on the loop's closing point (and past it, the tail):
    # the carrot is on the first side, not on the tail.
    assert_allclose(path.follow(np.array([0.0, 0.0]), 1.0), [1.0, 0.0])
    for position in ([2.0, 0.0], [3.0, 1.0], [3.0, 2.9], [1.5, 3.0], [0.0, 2.0], [0.0, 0.5]):
        path.follow(np.array(position), 1.0)
    assert path.progress == pytest.approx(11.5)
    assert_allclose(path.carrot, [0.0, -0.5])         # through the origin again, onto the tail
    assert not path.at_end


def test_a_loop_crossing_the_vehicle_is_not_cut_short():
    path = ReferencePath(LOOP)
    for x in np.linspace(0.0, 3.0, 16):               # along the first side only
        path.follow(np.array([x, 0.0]), 1.0)
    assert path.progress == pytest.approx(3.0)         # not 12 (the tail through the origin)


def test_the_end_of_the_path_is_the_final_carrot():
    path = ReferencePath(STRAIGHT)
    path.follow(np.array([4.0, 0.0]), 2.0)
    assert_allclose(path.follow(np.array([6.0, 0.0]), 2.0), [8.0, 0.0])
    assert not path.at_end
    assert_allclose(path.follow(np.array([9.5, 0.1]), 2.0), [10.0, 0.0])
    assert path.at_end
    assert_allclose(path.follow(np.array([12.0, 0.0]), 2.0), [10.0, 0.0])  # overshoot: the end
    assert_allclose(path.end, [10.0, 0.0])


def test_a_one_pose_path_is_a_goal_and_repeated_poses_are_harmless():
    single = ReferencePath(np.array([[2.0, 1.0]]))
    assert_allclose(single.follow(np.array([0.0, 0.0]), 2.0), [2.0, 1.0])
    assert single.at_end and single.length == 0.0
    repeated = ReferencePath(np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [2.0, 0.0]]))
    assert_allclose(repeated.follow(np.array([0.5, 0.2]), 1.0), [1.5, 0.0])
    assert np.all(np.isfinite(repeated.carrot))


def test_an_empty_path_is_refused():
    with pytest.raises(ValueError):
        ReferencePath(np.zeros((0, 2)))
