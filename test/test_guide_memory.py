"""
The guide memory (ellipsoid_planner/guide_memory.py): the last grid path reused while it holds.

Nothing moved: the reused path is the fresh search's. The vehicle moved along it: the path is
reused (no search) and every cell on it is still free. An ellipse moved onto it, the goal
moved, or the reuse count ran out: a new search. ``guide_reuse_solves`` 0: every call is the
plain guide's answer.
"""
from ellipsoid_planner.guide import ellipse_values, guide_goal
from ellipsoid_planner.guide_memory import entry_cell, GuideMemory
import numpy as np
from numpy.testing import assert_array_equal

GRID = {'resolution': 0.1, 'padding': 4.0, 'lookahead': 1.0, 'escape_radius': 0.5}
WALL = np.array([[0.0, 0.0, 0.4, 2.0, np.pi / 2]])      # across the way from start to goal
START, GOAL = np.array([-3.03, 0.07]), np.array([3.0, 0.0])


def _memory(reuse: int) -> GuideMemory:
    return GuideMemory(**GRID, reuse_solves=reuse)


def test_nothing_moved_reuses_the_fresh_search_path():
    memory = _memory(5)
    first = memory.goal(START, GOAL, WALL)
    again = memory.goal(START, GOAL, WALL)
    fresh = guide_goal(START, GOAL, WALL, **GRID)
    assert first.engaged and again.engaged and memory.searches == 1
    assert_array_equal(first.path, fresh.path)
    assert_array_equal(again.path, fresh.path)
    assert_array_equal(again.goal, fresh.goal)


def test_moved_along_the_path_reuses_it_collision_free():
    memory = _memory(5)
    path = memory.goal(START, GOAL, WALL).path
    for position in path[3:12:4]:
        moved = position + np.array([0.02, -0.03])
        result = memory.goal(moved, GOAL, WALL)
        assert result.engaged
        assert_array_equal(result.path[0], moved)
        assert np.all(ellipse_values(result.path[1:-1], WALL) >= 1.0)
    assert memory.searches == 1


def test_an_ellipse_moved_onto_the_path_triggers_a_search():
    memory = _memory(5)
    path = memory.goal(START, GOAL, WALL).path
    blocker = np.array([[*path[len(path) // 2], 0.3, 0.3, 0.0]])
    moved = np.vstack([WALL, blocker])
    result = memory.goal(START, GOAL, moved)
    assert memory.searches == 2
    assert np.all(ellipse_values(result.path[1:-1], moved) >= 1.0)
    assert_array_equal(result.path, guide_goal(START, GOAL, moved, **GRID).path)


def test_goal_moved_or_reuses_spent_trigger_a_search():
    memory = _memory(2)
    memory.goal(START, GOAL, WALL)
    memory.goal(START, GOAL, WALL)
    memory.goal(START, GOAL, WALL)
    assert memory.searches == 1
    memory.goal(START, GOAL, WALL)          # third reuse: over the limit of 2
    assert memory.searches == 2
    memory.goal(START, GOAL + np.array([0.0, 0.3]), WALL)
    assert memory.searches == 3


def test_no_reuse_is_the_plain_guide_every_call():
    memory = _memory(0)
    for shift in (0.0, 0.05, 0.1):
        position = START + np.array([shift, 0.0])
        result = memory.goal(position, GOAL, WALL)
        assert_array_equal(result.path, guide_goal(position, GOAL, WALL, **GRID).path)
    assert memory.searches == 3


def test_far_from_the_path_or_walled_off_entry_searches():
    memory = _memory(5)
    memory.goal(START, GOAL, WALL)
    memory.goal(START + np.array([0.0, 1.6]), GOAL, WALL)   # > lookahead from every cell
    assert memory.searches == 2


def test_entry_cell_prefers_the_way_on():
    cells = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [1.0, 0.0]])
    assert entry_cell(np.array([0.11, 0.02]), cells, 0.5) == 2     # 0.09 + 0.8 < 0.02 + 0.9
    assert entry_cell(np.array([5.0, 5.0]), cells, 0.5) is None
