"""
Measurement noise of a registered displacement from the registration's own fit (issue 16).

With ``displacement_measurement`` each frame's registration (:mod:`.registration`) is a
velocity measurement. The default noise is isotropic, ``registration_noise_m`` in every
direction: a 1 cm RMS fit of a body whose foot or corner is in view then counts as much as a
fit that leaves the motion free along a wall, and a young track whose first frames read rest
along a bar (the aperture: only the prior decides there) crept toward its speed by ~0.25 m/s
a frame (``docs/design.md`` section 9, "Where the moving-part velocity error comes from").

``tracker.registration_fit.model: fit`` (``config/perception_lidar.yaml``) takes the
covariance of ``(tx, ty)`` at the pivot (the track's last centre, which the measurement
carries) from the fit instead: the Gauss-Newton information ``J^T J`` of the fit's residuals
over ``(tx, ty, dtheta)`` (point-to-line rows plus the small point-to-point ones,
:attr:`RigidMotion.information`), over ``sigma^2`` with ``sigma`` the fit's residual RMS
floored at ``sigma_floor_m`` (range noise: a perfect fit of a few points is not a perfect
displacement), times ``inflation`` (neighbouring residuals are not independent). What the
isotropic model would say is kept as a prior on each direction, so a direction the fit leaves
free (along a wall) gets that variance back: ``registration_noise_m`` where the rest prior
counts (a long-seen slow wall stays static) and ``unobserved_noise_m`` on top where it does
not (a young or fast track); well observed directions get the fit's, smaller, variance.
Added in every direction: ``min_noise_m``, ``min_velocity_noise_mps`` x dt (the fit alone was
overconfident at 5 Hz) and ``relative_noise`` x the displacement. Opt-in, measured not to
help (``docs/design.md``): ``unpaired_weight`` and a chi-square ``gate`` whose failures take
the isotropic noise (at 20 Hz it rejected the good registrations that contradict a rest the
filter had made certain).
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_common.config_io import describe
from ellipsoid_perception.registration import RigidMotion
import numpy as np

REGISTRATION_NOISE_MODELS = ('isotropic', 'fit')
# [rad^2] prior variance of the registration's turn when the translation's marginal is taken:
# a weak regulariser (a turn of ~1 rad per frame is not a registration result).
_TURN_PRIOR_VAR = 1.0


@dataclass
class RegistrationFitConfig:
    """How a registration's displacement noise is set (``tracker.registration_fit``)."""

    model: str = describe(
        'isotropic', "displacement_measurement: 'isotropic' (registration_noise_m in every "
        "direction, unobserved_noise_m added along what the surface leaves free) or 'fit' "
        "(the covariance of the registration's own fit: small across a surface, "
        'registration_noise_m / unobserved_noise_m along what it leaves free; '
        'ellipsoid_perception/registration_noise.py)', choices=REGISTRATION_NOISE_MODELS)
    sigma_floor_m: float = describe(
        0.01, "model 'fit': the residual RMS [m] of a fit is taken as at least this (the "
              'range noise): a near-perfect fit of few points is no perfect displacement',
        above=0.0, high=1.0)
    inflation: float = describe(
        4.0, "model 'fit': the fit's covariance times this (residuals of neighbouring points "
             'are correlated, not independent)', above=0.0, high=1e4)
    min_noise_m: float = describe(
        0.005, "model 'fit': std [m] added in every direction (the noise of the carried "
               'centre no fit can remove)', low=0.0, high=1.0)
    min_velocity_noise_mps: float = describe(
        0.3, "model 'fit': std added in every direction, this x the frame interval [m/s]: a "
             "displacement over a longer interval is not a better velocity than this (a body's "
             'velocity turns and changes within it; at 5 Hz the fit alone was overconfident)',
        low=0.0, high=100.0)
    relative_noise: float = describe(
        0.0, "model 'fit': std added in every direction, this x the registered displacement "
             "of the track's centre [m/m]: a registration of a larger motion (a fast body, a "
             'low frame rate) pairs more points with the wrong ones than its residuals show',
        low=0.0, high=10.0)
    unpaired_weight: float = describe(
        0.0, "model 'fit': the fit's sigma^2 is its RMS^2 plus this x the share of the last "
             'points left unpaired x registration_gate_m^2 (1: the trimmed cost the '
             'registration minimises): a registration that paired half the points is less '
             'sure than its inliers say; 0 = the RMS alone', low=0.0, high=100.0)
    gate: float = describe(
        0.0, "model 'fit': a measurement whose position innovation has a chi-square (2 dof) "
             'above this under the fit noise takes the isotropic noise instead; 0 = no gate',
        low=0.0, high=1e6)


def fit_position_covariance(information: tuple[float, ...], sigma2_m2: float,
                            prior_var_m2: float, config: RegistrationFitConfig) -> np.ndarray:
    """
    Return the (2, 2) covariance [m^2] of a registered translation at the pivot.

    ``inv(J^T J / (inflation sigma^2) + prior)`` marginalised to ``(tx, ty)``, plus
    ``min_noise_m^2`` in every direction; the prior is ``prior_var_m2`` on each translation
    direction and :data:`_TURN_PRIOR_VAR` on the turn.

    :param information: upper triangle ``(h00, h01, h02, h11, h12, h22)`` of ``J^T J`` over
        ``(tx [m], ty [m], dtheta [rad])`` (:attr:`RigidMotion.information`).
    :param sigma2_m2: the fit's residual variance (:func:`fit_sigma2`) [m^2].
    :param prior_var_m2: what the isotropic model says of a direction the fit leaves free.
    """
    h00, h01, h02, h11, h12, h22 = information
    scale = 1.0 / (config.inflation * sigma2_m2)
    information_matrix = scale * np.array(((h00, h01, h02), (h01, h11, h12), (h02, h12, h22)))
    information_matrix += np.diag((1.0 / prior_var_m2, 1.0 / prior_var_m2, 1.0 / _TURN_PRIOR_VAR))
    covariance = np.linalg.inv(information_matrix)[:2, :2]
    return covariance + config.min_noise_m ** 2 * np.eye(2)


def fit_sigma2(motion: RigidMotion, gate_m: float, config: RegistrationFitConfig) -> float:
    """
    Return the residual variance [m^2] a registration's covariance is scaled by.

    ``max(rms, sigma_floor_m)^2`` plus ``unpaired_weight`` x the unpaired share x ``gate_m^2``.
    """
    unpaired = config.unpaired_weight * (1.0 - motion.inlier_share) * gate_m ** 2
    return max(motion.rms, config.sigma_floor_m) ** 2 + unpaired


def passes_gate(innovation_m: np.ndarray, predicted_cov_m2: np.ndarray,
                noise_m2: np.ndarray, gate: float) -> bool:
    """
    Tell whether a position innovation is within the chi-square ``gate`` (0: always).

    :param innovation_m: (2,) measured minus predicted position [m].
    :param predicted_cov_m2: (2, 2) the filter's predicted position covariance.
    :param noise_m2: (2, 2) the measurement's noise.
    """
    if gate <= 0.0:
        return True
    innovation = np.asarray(innovation_m, dtype=float)
    distance2 = innovation @ np.linalg.solve(predicted_cov_m2 + noise_m2, innovation)
    return bool(distance2 <= gate)


def registration_position_noise(motion: RigidMotion, prior_var_m2: float, gate_m: float,
                                config: RegistrationFitConfig, dt_s: float,
                                displacement_m: np.ndarray, innovation_m: np.ndarray,
                                predicted_cov_m2: np.ndarray) -> np.ndarray | None:
    """
    Return the fit model's (2, 2) position noise [m^2], or None where the isotropic one holds.

    None for ``model: isotropic`` and for a measurement that fails the gate
    (:func:`passes_gate`); otherwise :func:`fit_position_covariance` of ``motion``'s fit
    (``gate_m``: the registration's pairing distance, :func:`fit_sigma2`) plus
    ``relative_noise`` x ``|displacement_m|`` (the carried centre's move) and
    ``min_velocity_noise_mps`` x ``dt_s`` (the frame interval) in every direction.
    """
    if config.model != 'fit':
        return None
    noise = fit_position_covariance(motion.information, fit_sigma2(motion, gate_m, config),
                                    prior_var_m2, config)
    noise += ((config.relative_noise * float(np.hypot(*displacement_m))) ** 2
              + (config.min_velocity_noise_mps * dt_s) ** 2) * np.eye(2)
    if not passes_gate(innovation_m, predicted_cov_m2, noise, config.gate):
        return None
    return noise
