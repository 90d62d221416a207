"""
The planner's ``jit`` (ellipsoid_planner/compiled.py, solver_options.py): a speed knob only.

Without a compiler every path falls back to casadi's virtual machine and still solves. With gcc
a compiled function gives the same bits as the uncompiled one and its library is cached on
disk by source: the second request loads it, compiling nothing.
"""
from dataclasses import replace
import shutil

import casadi as ca
from ellipsoid_planner.compiled import compiled
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.mpc import MpcPlanner
import numpy as np
from numpy.testing import assert_array_equal
import pytest

NO_COMPILER = 'no-such-compiler-for-ellipsoid-nav'


def _function() -> ca.Function:
    x = ca.SX.sym('x', 3)
    p = ca.SX.sym('p', 2)
    value = ca.sin(x[0] * p[0]) + ca.sqrt(x[1] ** 2 + p[1]) * ca.cos(x[2])
    return ca.Function('jit_probe', [x, p], [value, ca.gradient(value, x)])


def _point() -> tuple[np.ndarray, np.ndarray]:
    return np.array([0.3, -1.2, 2.5]), np.array([1.7, 0.4])


def test_no_compiler_returns_the_function_itself(tmp_path):
    function = _function()
    assert compiled(function, NO_COMPILER, str(tmp_path)) is function
    assert not list(tmp_path.glob('*.so'))


@pytest.mark.skipif(shutil.which('gcc') is None, reason='needs gcc')
def test_compiled_function_is_bit_identical_and_cached(tmp_path, monkeypatch):
    function = _function()
    first = compiled(function, 'gcc', str(tmp_path))
    libraries = list(tmp_path.glob('*.so'))
    assert first is not function and len(libraries) == 1
    stamp = libraries[0].stat().st_mtime_ns
    for got, want in zip(first(*_point()), function(*_point())):
        assert_array_equal(np.asarray(got), np.asarray(want))

    def no_compile(*args, **kwargs):
        raise AssertionError('compiled again')

    monkeypatch.setattr('ellipsoid_planner.compiled.subprocess.run', no_compile)
    again = compiled(function, 'gcc', str(tmp_path))      # cached: loaded, not compiled
    assert again is not function
    assert list(tmp_path.glob('*.so')) == libraries
    assert libraries[0].stat().st_mtime_ns == stamp
    assert_array_equal(np.asarray(again(*_point())[0]), np.asarray(function(*_point())[0]))


@pytest.mark.skipif(shutil.which('gcc') is None, reason='needs gcc')
def test_a_corrupt_cached_library_is_rebuilt(tmp_path):
    function = _function()
    compiled(function, 'gcc', str(tmp_path / 'good'))
    name = next((tmp_path / 'good').glob('*.so')).name
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / name).write_bytes(b'truncated')      # passes exists(), does not load
    rebuilt = compiled(function, 'gcc', str(broken))
    assert rebuilt is not function                  # jit is not off for good
    assert (broken / name).stat().st_size > len(b'truncated')
    assert_array_equal(np.asarray(rebuilt(*_point())[0]), np.asarray(function(*_point())[0]))


def _small(**fields) -> PlannerConfig:
    return replace(PlannerConfig(), horizon=5, max_ellipses=1, **fields)


def _solve(planner: MpcPlanner):
    state = np.array([0.0, 0.0, 0.0, 0.0])
    return planner.solve(state, np.array([1.0, 0.0]), [], 0.0)


@pytest.mark.parametrize('solver', ['ipopt', 'scp'])
def test_jit_without_compiler_still_solves_the_same(solver):
    plain = _solve(MpcPlanner(_small(solver=solver)))
    fallback = _solve(MpcPlanner(_small(solver=solver, jit=True, jit_compiler=NO_COMPILER)))
    assert plain.ok and fallback.ok
    assert_array_equal(fallback.trajectory, plain.trajectory)
