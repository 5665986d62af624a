"""The observer / estimator options compared on the test-bed (docs/observers.md), by name.

The covariances are the test-bed's own sensor errors: the encoder's
quantization (one count, 6.2832e-5 rad: variance q^2/12 = 3.3e-10 rad^2)
and the camera's error (uniform within 0.25 cm at the tip, 1.25e-3 in
delta_1 = w/phi_1(L): variance 1.25e-3^2/3 = 5.2e-7).  Process noise is a
small unmodelled change of the velocities per sample (1e-7 (rad/s)^2; the
model is the plant's own RK4 ZOH, so Q only keeps the filter from trusting
it blindly; 1e-6 leaves the joint estimate 0.5 % low, 1e-4 lets one of three
runs diverge: see docs/observers.md).
"""

from __future__ import annotations

from dtctl.observe.spec import EstimatorOptions, ObserverOptions

__all__ = ["CAMERA_VARIANCE", "ENCODER_VARIANCE", "MEASUREMENT_COVARIANCE", "OPTIONS", "PROCESS_COVARIANCE"]

ENCODER_VARIANCE = (6.283185307179586e-05) ** 2 / 12.0
"""Variance of the encoder's quantization error at the hub, rad^2."""

CAMERA_VARIANCE = (0.0025 / 2.0) ** 2 / 3.0
"""Variance of the camera's error in delta_1 (uniform within 0.25 cm / phi_1(L) = 2)."""

PROCESS_COVARIANCE = (1e-12, 1e-7, 1e-12, 1e-7)
"""Q of the test-bed observers: diagonal over (x1, x2, x3, x4)."""

MEASUREMENT_COVARIANCE = (ENCODER_VARIANCE, CAMERA_VARIANCE)
"""R of the test-bed observers: diagonal over (encoder, camera)."""

_Q, _R = PROCESS_COVARIANCE, MEASUREMENT_COVARIANCE

OPTIONS = {
    "filter-rls": (ObserverOptions(type="filter"), EstimatorOptions(type="rls")),
    "filter-filtered-rls": (ObserverOptions(type="filter"), EstimatorOptions(type="filtered-rls", bandwidth=5.0)),
    "filter-filtered-rls-10": (ObserverOptions(type="filter"), EstimatorOptions(type="filtered-rls", bandwidth=10.0)),
    "ekf-rls": (ObserverOptions(type="ekf", Q=_Q, R=_R, P0=1e-8), EstimatorOptions(type="rls", source="observer")),
    "ekf-filtered-rls": (ObserverOptions(type="ekf", Q=_Q, R=_R, P0=1e-8), EstimatorOptions(type="filtered-rls", source="observer", bandwidth=5.0)),
    "ekf-filtered-rls-measured": (ObserverOptions(type="ekf", Q=_Q, R=_R, P0=1e-8), EstimatorOptions(type="filtered-rls", source="measured", bandwidth=5.0)),
    "joint-ekf": (ObserverOptions(type="joint-ekf", Q=_Q, R=_R, P0=1e-8, parameter_P0=1.0), EstimatorOptions(type="none")),
    "luenberger-rls": (ObserverOptions(type="luenberger", Q=_Q, R=_R), EstimatorOptions(type="rls", source="observer")),
    "luenberger-filtered-rls-measured": (ObserverOptions(type="luenberger", Q=_Q, R=_R), EstimatorOptions(type="filtered-rls", source="measured", bandwidth=5.0)),
}
"""name -> (ObserverOptions, EstimatorOptions)."""
