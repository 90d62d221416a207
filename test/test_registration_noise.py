"""
A registered displacement's noise from its own fit (``tracker.registration_fit``, issue 16).

The isotropic model takes every registration as ``registration_noise_m`` in every direction,
so a track that read rest along a bar while it saw only the bar crept toward the bar's speed
once the bar's foot came into view. The fit model's covariance is small across what the points
pin and the isotropic prior along what they leave free (a straight wall stays static).
"""
from __future__ import annotations

from dataclasses import replace
import math

from ellipsoid_perception.config import PerceptionConfig, TrackerConfig
from ellipsoid_perception.registration import best_motion
from ellipsoid_perception.registration_noise import (fit_position_covariance, fit_sigma2,
                                                     passes_gate, registration_position_noise,
                                                     RegistrationFitConfig)
from moving_l import bar_then_l, vx_errors
import numpy as np
import pytest

GATE_M = 0.2
PRIOR_VAR_M2 = 0.05 ** 2        # registration_noise_m of config/perception_lidar.yaml
RATE_HZ = 20.0
SPEED_MPS = 3.0
BAR_ONLY_FRAMES = 6             # past rest_prior_min_age: the rest read along the bar counts


def _wall_hits(sensor_x: float, seed: int) -> np.ndarray:
    """Return the hits of 40 beams from (sensor_x, 0) on the wall y = 2, x in [-3, 3]."""
    rng = np.random.default_rng(seed)
    x = sensor_x + 2.0 / np.tan(np.linspace(0.35, math.pi - 0.35, 40))
    points = np.column_stack((x[np.abs(x) <= 3.0], np.full(np.count_nonzero(np.abs(x) <= 3.0),
                                                           2.0)))
    return points + rng.normal(0.0, 0.005, points.shape)


def test_a_straight_wall_is_pinned_across_and_free_along():
    motion = best_motion(_wall_hits(0.0, 0), _wall_hits(0.3, 1), [], GATE_M, 8, 0.7)
    config = RegistrationFitConfig(model='fit')
    covariance = fit_position_covariance(motion.information, fit_sigma2(motion, GATE_M, config),
                                         PRIOR_VAR_M2, config)
    along, across = covariance[0, 0], covariance[1, 1]     # the wall runs along x
    assert along > 0.8 * PRIOR_VAR_M2, 'along the wall: the prior, not the fit'
    assert along < 1.2 * PRIOR_VAR_M2 + 0.01 ** 2
    assert math.sqrt(across) < 0.01, 'across the wall the fit pins the motion (< 1 cm)'
    assert abs(covariance[0, 1]) < 0.1 * math.sqrt(along * across)


def test_a_worse_fit_is_less_certain():
    motion = best_motion(_wall_hits(0.0, 0), _wall_hits(0.3, 1), [], GATE_M, 8, 0.7)
    config = RegistrationFitConfig(model='fit')

    def across_var(changed, fit_config=config) -> float:
        sigma2 = fit_sigma2(changed, GATE_M, fit_config)
        return fit_position_covariance(motion.information, sigma2, PRIOR_VAR_M2,
                                       fit_config)[1, 1]

    tight = across_var(replace(motion, rms=0.005))
    assert across_var(replace(motion, rms=0.05)) > 5.0 * tight, 'sigma 5 cm against 1 cm'
    assert across_var(replace(motion, rms=0.0)) == pytest.approx(tight, rel=1e-9), 'floor'
    half = replace(motion, rms=0.005, inlier_share=0.5)
    assert across_var(half) == pytest.approx(tight, rel=1e-9), 'unpaired_weight 0: RMS alone'
    assert across_var(half, replace(config, unpaired_weight=1.0)) > 5.0 * tight


def test_the_gate_falls_back_to_isotropic():
    motion = best_motion(_wall_hits(0.0, 0), _wall_hits(0.3, 1), [], GATE_M, 8, 0.7)
    config = RegistrationFitConfig(model='fit', gate=13.8)
    small_p = np.eye(2) * 1e-4

    def noise(innovation_m, fit_config=config):
        return registration_position_noise(motion, PRIOR_VAR_M2, GATE_M, fit_config,
                                           0.05, np.zeros(2), np.asarray(innovation_m),
                                           small_p)

    assert noise([0.0, 0.01]) is not None
    assert noise([0.0, 0.2]) is None, 'a 20 cm jump across a pinned wall'
    assert noise([0.0, 0.2], replace(config, gate=0.0)) is not None, 'gate 0: off'
    assert passes_gate(np.array([0.0, 5.0]), small_p, small_p, 0.0)
    assert noise([0.0, 0.0], RegistrationFitConfig()) is None, 'isotropic by default'


def test_the_floors_grow_with_the_interval_and_the_displacement():
    motion = best_motion(_wall_hits(0.0, 0), _wall_hits(0.3, 1), [], GATE_M, 8, 0.7)
    bare = RegistrationFitConfig(model='fit', min_velocity_noise_mps=0.0)
    floored = replace(bare, min_velocity_noise_mps=0.2, relative_noise=0.1)

    def across_var(config, dt_s, displacement_m) -> float:
        return registration_position_noise(motion, PRIOR_VAR_M2, GATE_M, config, dt_s,
                                           np.array(displacement_m), np.zeros(2),
                                           np.eye(2))[1, 1]

    base = across_var(bare, 0.05, [0.0, 0.0])
    assert across_var(floored, 0.05, [0.0, 0.0]) == pytest.approx(base + 0.01 ** 2)
    assert across_var(floored, 0.2, [0.0, 0.0]) == pytest.approx(base + 0.04 ** 2)
    assert across_var(floored, 0.0, [0.3, 0.4]) == pytest.approx(base + 0.05 ** 2)


def _bar_then_l(seed: int = 3) -> list[np.ndarray]:
    """Return the L's frames (:func:`moving_l.bar_then_l`), its foot seen from BAR_ONLY_FRAMES."""
    return bar_then_l(SPEED_MPS, RATE_HZ, BAR_ONLY_FRAMES, BAR_ONLY_FRAMES + 16, seed)


def _vx_errors(model: str, after_frames: int, **fit_fields) -> np.ndarray:
    """Return |vx - SPEED_MPS| [m/s] of the one track, from ``after_frames`` after the foot."""
    config = TrackerConfig(motion_source='points', moving_prior_speed=1.0,
                           displacement_measurement=True, registration_noise_m=0.05,
                           unobserved_noise_m=1.0, rest_prior_min_age=3,
                           registration_fit=RegistrationFitConfig(model=model, **fit_fields))
    errors = vx_errors(config, _bar_then_l(), SPEED_MPS, RATE_HZ)
    return errors[BAR_ONLY_FRAMES + after_frames - 1:]


@pytest.mark.parametrize('velocity_floor_mps, frames', [(0.0, 4), (0.3, 7)])
def test_the_fit_model_believes_a_pinned_mover_within_a_few_frames(velocity_floor_mps, frames):
    fit = _vx_errors('fit', frames, min_velocity_noise_mps=velocity_floor_mps)
    isotropic = _vx_errors('isotropic', frames)
    assert np.max(fit) < 0.3, fit
    assert isotropic[0] > 0.9, 'the isotropic model creeps from the rest read'
    assert np.all(fit < isotropic), (fit, isotropic)


def test_the_model_is_validated():
    config = PerceptionConfig()
    config.tracker.registration_fit.model = 'anisotropic'
    with pytest.raises(ValueError):
        config.validate()
    config.tracker.registration_fit.model = 'fit'
    config.tracker.registration_fit.inflation = 0.0
    with pytest.raises(ValueError):
        config.validate()
