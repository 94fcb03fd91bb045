"""The truth of one run, drawn from the team's knowledge with the run's seed.

The scenario's physical sections hold the nominal values the flight team knows, ``knowledge``
their 1-sigma uncertainties (:class:`spin_att_nodes.sim.scenario.Knowledge`). :func:`draw_world`
draws the true values from ``N(nominal, sigma^2)`` (noise levels log-normally) with
``default_rng([seed, crc32("world")])``, so the same seed gives the same world, and
``knowledge.fixed`` replaces any drawn value by a given one (names: :data:`DRAWN`). Drawing with
every sigma 0 gives the nominal world (``mica_ideal``). The estimators never see a :class:`World`:
they get the nominal values from their parameter file.

Magnetometer calibration (the sensor model of :func:`apply_mag_calibration`):
``m = C b_body + b_hard``, ``C = (I + diag(s)) T R_mis (I + S_soft)``, with
``s`` the scale errors, ``T`` the lower-triangular non-orthogonality matrix
``[[1, 0, 0], [a, 1, 0], [b, c, 1]]``, ``R_mis`` the body-to-sensor rotation of the small
misalignment rotation vector, ``S_soft`` the symmetric soft-iron matrix and ``b_hard`` the hard
iron (in sensor axes). Samples are stamped ``mag_time_tag_s`` late: the sample stamped ``t``
measured the field at ``t - mag_time_tag_s``.

Field beyond IGRF (:func:`extra_field_ecef_t`): a constant external vector plus a crustal /
current-structure part ``sum_k a_k cos(k_k . r + phi_k)`` of random plane waves with
``|k_k| = 2 pi / L`` (``L`` the correlation length): smooth along the trajectory.

Horizon (:func:`horizon_altitude_m`): ``h = h_mean + A cos(az - az_0)``, with ``az`` the azimuth
of the boresight's horizontal projection at the vehicle (east of north), so the altitude varies
with the tangent point of each crossing.
"""
from __future__ import annotations

import dataclasses
import math
import zlib
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.earth.horizon import azimuth_rad
from spin_att_nodes.sim.scenario import Scenario, ScenarioError

Array = NDArray[np.float64]
CRUSTAL_MODES = 8
PCV_TERMS = 4
"""Per-antenna pattern terms: (z^2 cos az, z^2 sin az, z^2 cos 2az, z^2 sin 2az), z = off-boresight / 90 deg."""


@dataclasses.dataclass(frozen=True)
class World:
    """True values of one run (SI units; rotation vectors in rad)."""

    inertia_kg_m2: Array
    principal_axis_misalignment_rad: Array
    """Rotation vector of the body frame relative to the principal frame: ``v_principal = R v_body``."""
    spin_rate_hz: float
    antenna_positions_body_m: Array
    bias_noise_psd_s2_s: float
    drift_noise_psd_s2_s3: float
    h_minus1: float
    mag_noise_sigma_t: float
    mag_hard_iron_t: Array
    mag_scale: Array
    mag_nonorthogonality_rad: Array
    mag_misalignment_rad: Array
    mag_soft_iron: Array
    mag_time_tag_s: float
    hci_boresight_body: Array
    hci_horizon_altitude_m: float
    hci_horizon_azimuth_rad: float
    hci_timing_bias_s: float
    hci_timing_sigma_s: float
    pco_neu_m: Array
    """Per antenna phase-centre offset (antenna frame N, E, U: gnss.antex.antenna_axes), m."""
    pcv_terms_m: Array
    """(n_antennas, PCV_TERMS) unit-to-unit pattern coefficients at 90 deg off boresight, m."""
    external_field_ecef_t: Array
    crustal_wavevectors_1_m: Array
    crustal_amplitudes_t: Array
    crustal_phases_rad: Array

    @property
    def body_from_principal(self) -> Array:
        """Quaternion ``q_m`` with ``q_body_eci = q_principal_eci (x) q_m``."""
        return quat.from_rotation_vector(self.principal_axis_misalignment_rad)

    def inertia_body_kg_m2(self) -> Array:
        """The true inertia tensor in the body frame (products of inertia from the misalignment)."""
        r = quat.rotation_matrix(self.body_from_principal)
        return r @ np.diag(self.inertia_kg_m2) @ r.T

    def mag_calibration_matrix(self) -> Array:
        """``C`` of ``m = C b_body + b_hard`` (module docstring)."""
        a, b, c = self.mag_nonorthogonality_rad
        nonorth = np.array([[1.0, 0.0, 0.0], [a, 1.0, 0.0], [b, c, 1.0]])
        mis = quat.rotation_matrix(quat.from_rotation_vector(self.mag_misalignment_rad)).T
        return np.diag(1.0 + self.mag_scale) @ nonorth @ mis @ (np.eye(3) + self.mag_soft_iron)


DRAWN = tuple(f.name for f in dataclasses.fields(World))
"""Names a scenario may fix in ``knowledge.fixed``."""


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(b"world")])


def _mag_rng(seed: int) -> np.random.Generator:
    """The magnetometer's generator (``simulate.rng_for(seed, "mag")``)."""
    return np.random.default_rng([seed, zlib.crc32(b"mag")])


def draw_world(sc: Scenario) -> World:
    """Draw the truth of ``sc`` from its nominal values and ``knowledge`` (module docstring).

    Raises:
        ScenarioError: ``knowledge.fixed`` names an unknown value or one of the wrong shape.
    """
    kn, er = sc.knowledge, sc.errors
    rng = _rng(sc.seed)
    n_ant = len(sc.antennas.ids)
    deg = math.pi / 180.0

    def normal(shape: int | tuple[int, ...] = ()) -> Any:
        return rng.standard_normal(shape)

    def lognormal() -> float:
        return float(np.exp(kn.noise_level_sigma_log * normal()))

    soft = kn.mag_soft_iron_sigma * normal((3, 3))
    ext_on, pc_on, hci_on = er.external_field.enabled, er.phase_centre.enabled, er.hci.enabled
    pc = er.phase_centre
    pco = np.zeros((n_ant, 3))
    pco[:, :2] = pc.pco_horizontal_sigma_m * normal((n_ant, 2))
    pco[:, 2] = pc.pco_up_m
    directions = normal((CRUSTAL_MODES, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    mag_cal = er.magnetometer.enabled
    values: dict[str, Any] = {
        "inertia_kg_m2": np.asarray(sc.rigid_body.principal_inertia_kg_m2) * (1.0 + kn.inertia_sigma_fraction * normal(3)),
        "principal_axis_misalignment_rad": kn.principal_axis_misalignment_sigma_deg * deg * normal(3),
        "spin_rate_hz": sc.rigid_body.spin_rate_hz + kn.spin_rate_sigma_hz * float(normal()),
        "antenna_positions_body_m": np.asarray(sc.antennas.positions_body_m, dtype=float)
        + kn.antenna_position_sigma_m * normal((n_ant, 3)),
        "bias_noise_psd_s2_s": sc.receiver_clock.bias_noise_psd_s2_s * lognormal(),
        "drift_noise_psd_s2_s3": sc.receiver_clock.drift_noise_psd_s2_s3 * lognormal(),
        "h_minus1": er.oscillator_flicker.h_minus1 * lognormal() * er.oscillator_flicker.enabled,
        "mag_noise_sigma_t": sc.magnetometer.noise_sigma_t * lognormal(),
        # the hard iron comes first in the magnetometer's own stream (sim/sensors.py skips it), so a
        # world without calibration errors gives the magnetometer samples of the ideal world; the
        # world's stream still advances by 3 here, which keeps its later draws where they were
        "mag_hard_iron_t": sc.magnetometer.bias_sigma_t * _mag_rng(sc.seed).standard_normal(3) + 0.0 * normal(3),
        "mag_scale": kn.mag_scale_sigma * normal(3) * mag_cal,
        "mag_nonorthogonality_rad": kn.mag_nonorthogonality_sigma_deg * deg * normal(3) * mag_cal,
        "mag_misalignment_rad": kn.mag_misalignment_sigma_deg * deg * normal(3) * mag_cal,
        "mag_soft_iron": 0.5 * (soft + soft.T) * mag_cal,
        "mag_time_tag_s": kn.mag_time_tag_sigma_s * float(normal()) * mag_cal,
        "hci_boresight_body": _misaligned(sc.hci.boresight_body, kn.hci_boresight_sigma_deg * deg * normal(3) * hci_on),
        "hci_horizon_altitude_m": sc.hci.horizon_altitude_m + kn.hci_horizon_altitude_sigma_m * float(normal()) * hci_on,
        "hci_horizon_azimuth_rad": float(rng.uniform(0.0, 2.0 * math.pi)),
        "hci_timing_bias_s": kn.hci_timing_bias_sigma_s * float(normal()) * hci_on,
        "hci_timing_sigma_s": sc.hci.timing_sigma_s * lognormal(),
        "pco_neu_m": pco * pc_on,
        "pcv_terms_m": pc.unit_to_unit_sigma_m * normal((n_ant, PCV_TERMS)) * pc_on,
        "external_field_ecef_t": er.external_field.external_sigma_t * normal(3) * ext_on,
        "crustal_wavevectors_1_m": 2.0 * math.pi / er.external_field.correlation_length_m * directions,
        "crustal_amplitudes_t": er.external_field.crustal_sigma_t * math.sqrt(2.0 / CRUSTAL_MODES)
        * normal((CRUSTAL_MODES, 3)) * ext_on,
        "crustal_phases_rad": rng.uniform(0.0, 2.0 * math.pi, CRUSTAL_MODES),
    }
    for name, value in kn.fixed.items():
        if name not in values:
            raise ScenarioError(f"knowledge.fixed.{name}: unknown drawn value (expected one of {', '.join(DRAWN)})")
        old = values[name]
        new = np.asarray(value, dtype=float)
        if np.shape(old) != new.shape:
            raise ScenarioError(f"knowledge.fixed.{name}: expected shape {np.shape(old)}, got {value!r}")
        values[name] = float(new) if np.ndim(old) == 0 else new
    return World(**values)


def _misaligned(nominal_body: ArrayLike, rotation_vector_rad: Array) -> Array:
    """The unit nominal vector turned by a small rotation (exactly the unit vector for none)."""
    v = np.asarray(nominal_body, dtype=float)
    v = v / np.linalg.norm(v)
    if not np.any(rotation_vector_rad):
        return v
    return np.asarray(quat.rotation_matrix(quat.from_rotation_vector(rotation_vector_rad)) @ v)


def apply_mag_calibration(field_body_t: ArrayLike, world: World) -> Array:
    """What the magnetometer reads (noise-free) for the body-frame field ``b``: ``C b + b_hard``, T."""
    b = np.asarray(field_body_t, dtype=float)
    return b @ world.mag_calibration_matrix().T + world.mag_hard_iron_t


def remove_mag_calibration(reading_t: ArrayLike, world: World) -> Array:
    """The inverse of :func:`apply_mag_calibration`: ``C^-1 (m - b_hard)``, T."""
    m = np.asarray(reading_t, dtype=float) - world.mag_hard_iron_t
    return np.asarray(np.linalg.solve(world.mag_calibration_matrix(), m.T).T)


def extra_field_ecef_t(r_ecef_m: ArrayLike, world: World) -> Array:
    """Field beyond IGRF at ECEF positions ``r`` (N, 3), ECEF components, T."""
    r = np.asarray(r_ecef_m, dtype=float)
    arg = r @ world.crustal_wavevectors_1_m.T + world.crustal_phases_rad
    return np.asarray(world.external_field_ecef_t + np.cos(arg) @ world.crustal_amplitudes_t)


def horizon_altitude_m(boresight_eci: ArrayLike, r_eci_m: ArrayLike, world: World, variation_m: float) -> Array:
    """The horizon altitude seen along ``boresight`` from ``r`` (module docstring), m."""
    az = azimuth_rad(boresight_eci, r_eci_m)
    return world.hci_horizon_altitude_m + variation_m * np.cos(az - world.hci_horizon_azimuth_rad)
