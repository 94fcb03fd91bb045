"""Simulation scenario: a YAML file parsed once into frozen dataclasses and validated.

Every physical parameter carries its unit in its name. Unknown keys, missing keys, wrong types
and out-of-range values raise :class:`ScenarioError` with a one-line message naming the dotted
field, e.g. ``window.duration_s: must be > 0, got -1.0``. The shipped default is
``spin_att_nodes/data/scenarios/mica_realistic.yaml``; ``mica_ideal.yaml`` is the world the
estimators assume (for verification against the Cramér-Rao bound).

What the flight team knows is kept apart from the truth: the physical sections (``rigid_body``,
``antennas``, ``magnetometer``, ``hci``, ``receiver_clock``) hold the team's *nominal* values,
``knowledge`` their 1-sigma uncertainties, and the truth of a run is drawn from both with the
run's seed (:mod:`spin_att_nodes.sim.world`); ``knowledge.fixed`` fixes any drawn value.
``errors`` holds the error sources a real flight has, each a block with its magnitude, its
``source`` (where the magnitude comes from) and ``enabled``.
"""
from __future__ import annotations

import dataclasses
import datetime as dt
import math
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from spin_att_nodes.io import yaml_safe

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
SCENARIO_DIR = DATA_DIR / "scenarios"
DEFAULT_SCENARIO = SCENARIO_DIR / "mica_realistic.yaml"
IDEAL_SCENARIO = SCENARIO_DIR / "mica_ideal.yaml"
EPHEMERIS_DIR = DATA_DIR / "ephemeris"
GPS_EPOCH = dt.datetime(1980, 1, 6)
ENCODINGS = {"real": 0, "complex": 1}
"""Scenario encoding name -> RfBurst.encoding value."""
BURST_MODES = ("burst", "continuous")


class ScenarioError(ValueError):
    """A scenario value is missing, unknown or out of range; the message names the field."""


@dataclasses.dataclass(frozen=True)
class Epoch:
    launch_gps_time: str
    """Launch time in the GPS time scale (no leap seconds), ISO 8601 ``YYYY-MM-DDTHH:MM:SS``."""
    ephemeris_file: str
    """RINEX 2/3 navigation file; a bare name is looked up in ``data/ephemeris``."""

    @property
    def launch_gps_s(self) -> float:
        """Launch time, GPS seconds since 1980-01-06."""
        return (dt.datetime.fromisoformat(self.launch_gps_time) - GPS_EPOCH).total_seconds()

    @property
    def ephemeris_path(self) -> Path:
        path = Path(self.ephemeris_file)
        return path if path.is_absolute() or path.parent != Path(".") else EPHEMERIS_DIR / path


@dataclasses.dataclass(frozen=True)
class Window:
    start_after_launch_s: float
    duration_s: float


@dataclasses.dataclass(frozen=True)
class Launch:
    latitude_deg: float
    longitude_deg: float
    height_m: float
    azimuth_deg: float
    elevation_deg: float
    burn_time_s: float
    thrust_acceleration_m_s2: float


@dataclasses.dataclass(frozen=True)
class RigidBody:
    principal_inertia_kg_m2: tuple[float, ...]
    """(Jx, Jy, Jz) in the body frame; z must be the minor axis."""
    spin_rate_hz: float
    initial_coning_deg: float
    spin_axis_azimuth_deg: float
    """Azimuth of the angular momentum in the launch-site ENU frame at the window start."""
    spin_axis_elevation_deg: float
    initial_spin_phase_deg: float
    dissipation_enabled: bool
    dissipation_coefficient_kg_m2_s: float
    """c in the damping torque ``tau = -c (omega - (omega.h) h / |h|^2)`` (tau is normal to h)."""


@dataclasses.dataclass(frozen=True)
class Antennas:
    ids: tuple[str, ...]
    positions_body_m: tuple[tuple[float, ...], ...]
    boresight_body: tuple[float, ...]
    gain_rolloff_db_at_90_deg: float
    """Gain is ``-rolloff (theta / 90 deg)^2`` dB at off-boresight angle theta."""
    blockage_cutoff_deg: float
    line_bias_m: float
    """Constant carrier-phase offset of antenna 0's RF chain relative to antenna 1, m."""


@dataclasses.dataclass(frozen=True)
class FrontEnd:
    sample_rate_hz: float
    if_frequency_hz: float
    center_frequency_hz: float
    encoding: str
    bits_per_sample: int
    agc_threshold_sigma: float
    """2-bit quantiser magnitude threshold in units of the total input standard deviation."""
    cn0_boresight_dbhz: float


@dataclasses.dataclass(frozen=True)
class ReceiverClock:
    bias_s: float
    drift_s_s: float
    bias_noise_psd_s2_s: float
    """White frequency noise: spectral density of the clock bias random walk, s^2/s."""
    drift_noise_psd_s2_s3: float
    """Random-walk frequency noise: spectral density of the drift random walk, s^2/s^3."""


@dataclasses.dataclass(frozen=True)
class Bursts:
    mode: str
    duration_s: float
    period_s: float


@dataclasses.dataclass(frozen=True)
class Truth:
    grid_step_s: float
    attitude_rate_hz: float


@dataclasses.dataclass(frozen=True)
class SecondaryReceiver:
    rate_hz: float
    position_sigma_m: float
    velocity_sigma_m_s: float
    clock_bias_s: float
    clock_drift_s_s: float


@dataclasses.dataclass(frozen=True)
class Magnetometer:
    rate_hz: float
    noise_sigma_t: float
    bias_sigma_t: float


@dataclasses.dataclass(frozen=True)
class Hci:
    sensor_id: int
    boresight_body: tuple[float, ...]
    horizon_altitude_m: float
    timing_sigma_s: float


@dataclasses.dataclass(frozen=True)
class Multipath:
    enabled: bool
    relative_amplitude: float
    excess_delay_m: float


@dataclasses.dataclass(frozen=True)
class Knowledge:
    """1-sigma of the team's pre-flight knowledge of the nominal values in the physical sections.

    The truth is drawn from these (:func:`spin_att_nodes.sim.world.draw_world`); 0 makes the truth
    the nominal value. ``fixed`` maps a drawn value's name (``world.DRAWN``) to a fixed truth.
    """

    inertia_sigma_fraction: float
    """Each principal moment, relative (a pre-flight mass-properties measurement)."""
    principal_axis_misalignment_sigma_deg: float
    """Per axis: principal axes against the body (products of inertia unknown)."""
    spin_rate_sigma_hz: float
    antenna_position_sigma_m: float
    """Per axis, surveyed antenna reference points."""
    noise_level_sigma_log: float
    """1-sigma of ln(true / specified) of every noise level (oscillator, magnetometer, HCI)."""
    mag_scale_sigma: float
    mag_nonorthogonality_sigma_deg: float
    mag_misalignment_sigma_deg: float
    mag_soft_iron_sigma: float
    """Per element of the symmetric soft-iron matrix (relative); the hard iron is magnetometer.bias_sigma_t."""
    mag_time_tag_sigma_s: float
    hci_boresight_sigma_deg: float
    hci_horizon_altitude_sigma_m: float
    """Mean horizon altitude of the flight against hci.horizon_altitude_m."""
    hci_timing_bias_sigma_s: float
    field_model_sigma_t: float
    """Field beyond IGRF (external + crustal), 1 sigma per axis: what the estimators are told."""
    phase_pattern_sigma_m: float
    """Single-differenced phase error of the antenna patterns and the vehicle multipath (budget)."""
    fixed: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class PhaseCentre:
    """Antenna phase-centre offset (PCO) and variation (PCV), per antenna (:mod:`.pattern`)."""

    enabled: bool
    source: str
    antex_file: str
    """ANTEX 1.4 file (one entry per antenna type below); empty: the parametric patch model."""
    antenna_types: tuple[str, ...]
    pco_up_m: float
    pco_horizontal_sigma_m: float
    pcv_low_elevation_m: float
    """Mean PCV at 90 deg off boresight (the pattern is 0 at boresight)."""
    unit_to_unit_sigma_m: float
    """1-sigma of each antenna's own pattern terms (azimuth-dependent), at 90 deg off boresight."""


@dataclasses.dataclass(frozen=True)
class Reflector:
    point_body_m: tuple[float, ...]
    normal_body: tuple[float, ...]
    """Unit normal toward the antennas' side."""
    radius_m: float
    """The flat surface is the disc of this radius about ``point_body_m``."""


@dataclasses.dataclass(frozen=True)
class VehicleMultipath:
    """Specular reflections from body-fixed flat surfaces (:mod:`.reflections`)."""

    enabled: bool
    source: str
    reflection_coefficient: float
    """Amplitude ratio of the reflected to the incident co-polar (RHCP) wave at the surface."""
    reflectors: tuple[Reflector, ...]


@dataclasses.dataclass(frozen=True)
class RfChains:
    """Per antenna chain: band-pass filter, differential group delay and drifting line bias."""

    enabled: bool
    source: str
    bandwidth_hz: float
    """Two-sided -3 dB bandwidth of the band-pass filter about the IF."""
    filter_order: int
    """Butterworth order of the magnitude response."""
    differential_group_delay_s: float
    """Antenna 1's chain delays its signal this much more than antenna 0's."""
    line_bias_drift_m_s: float
    """Rate of the differential line bias (temperature), m/s."""


@dataclasses.dataclass(frozen=True)
class MagnetometerErrors:
    """Scale, non-orthogonality, misalignment, soft iron and time tag drawn from ``knowledge``."""

    enabled: bool
    source: str


@dataclasses.dataclass(frozen=True)
class ExternalField:
    """Field beyond IGRF: a constant external part plus a crustal part smooth along the path."""

    enabled: bool
    source: str
    external_sigma_t: float
    crustal_sigma_t: float
    correlation_length_m: float


@dataclasses.dataclass(frozen=True)
class HciErrors:
    """Horizon altitude varying with the tangent point; boresight and timing bias from ``knowledge``."""

    enabled: bool
    source: str
    horizon_variation_m: float
    """Amplitude of the horizon altitude's variation with the tangent point's azimuth."""


@dataclasses.dataclass(frozen=True)
class OscillatorFlicker:
    enabled: bool
    source: str
    h_minus1: float
    """Flicker frequency noise: S_y(f) = h_-1 / f (Allan deviation sqrt(2 ln 2 h_-1))."""


@dataclasses.dataclass(frozen=True)
class Errors:
    phase_centre: PhaseCentre
    vehicle_multipath: VehicleMultipath
    rf_chains: RfChains
    magnetometer: MagnetometerErrors
    external_field: ExternalField
    hci: HciErrors
    oscillator_flicker: OscillatorFlicker

    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self))

    def without(self, *names: str) -> Errors:
        """A copy with the named error sources switched off."""
        return dataclasses.replace(self, **{n: dataclasses.replace(getattr(self, n), enabled=False) for n in names})


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    epoch: Epoch
    window: Window
    launch: Launch
    rigid_body: RigidBody
    antennas: Antennas
    front_end: FrontEnd
    receiver_clock: ReceiverClock
    bursts: Bursts
    truth: Truth
    secondary_receiver: SecondaryReceiver
    magnetometer: Magnetometer
    hci: Hci
    multipath: Multipath
    knowledge: Knowledge
    errors: Errors

    @property
    def start_gps_s(self) -> float:
        """GPS time of the first simulated sample (window start), s."""
        return self.epoch.launch_gps_s + self.window.start_after_launch_s

    @property
    def samples_per_burst(self) -> int:
        return round(self.bursts.duration_s * self.front_end.sample_rate_hz)

    @property
    def burst_starts_rel_s(self) -> list[float]:
        """Burst start times relative to the window start (whole milliseconds), s."""
        n = math.floor(self.window.duration_s / self.bursts.period_s + 1e-9)
        return [k * self.bursts.period_s for k in range(n)]

    def replace_seed(self, seed: int) -> Scenario:
        """A copy with another seed, validated again."""
        new = dataclasses.replace(self, seed=seed)
        validate(new)
        return new

    def replace(self, section: str, **changes: Any) -> Scenario:
        """A copy with fields of one section changed, validated again."""
        new = dataclasses.replace(self, **{section: dataclasses.replace(getattr(self, section), **changes)})
        validate(new)
        return new

    def with_window(self, start_after_launch_s: float | None = None, duration_s: float | None = None) -> Scenario:
        """A copy with the window's start and/or duration changed (``None`` keeps the scenario's)."""
        changes = {k: v for k, v in (("start_after_launch_s", start_after_launch_s), ("duration_s", duration_s))
                   if v is not None}
        return self.replace("window", **changes) if changes else self


def _convert(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{where}: expected a list, got {value!r}")
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        return tuple(_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value))
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, str):  # YAML 1.1 reads 5.714e6 (no dot before e, no sign) as a string
            try:
                value = float(value)
            except ValueError:
                raise ScenarioError(f"{where}: expected a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ScenarioError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is dict:
        if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
            raise ScenarioError(f"{where}: expected a mapping of names, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where)
    raise TypeError(f"{where}: unsupported field type {hint!r}")


def _build(cls: Any, data: Any, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{where or 'scenario'}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)
    names = [f.name for f in fields]
    optional = {f.name for f in fields if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING}
    prefix = f"{where}." if where else ""
    for key in data:
        if key not in names:
            raise ScenarioError(f"{prefix}{key}: unknown key (expected one of {', '.join(names)})")
    kwargs = {}
    for name in names:
        if name not in data:
            if name in optional:
                continue
            raise ScenarioError(f"{prefix}{name}: missing")
        kwargs[name] = _convert(data[name], hints[name], f"{prefix}{name}")
    return cls(**kwargs)


def _require(ok: bool, field: str, message: str, value: Any) -> None:
    if not ok:
        raise ScenarioError(f"{field}: {message}, got {value!r}")


def _positive(field: str, value: float) -> None:
    _require(value > 0.0, field, "must be > 0", value)


def _non_negative(field: str, value: float) -> None:
    _require(value >= 0.0, field, "must be >= 0", value)


def _unit_vector(field: str, value: tuple[float, ...]) -> None:
    _require(len(value) == 3 and math.hypot(*value) > 1e-9, field, "must be a non-zero 3-vector", value)


def _whole_ms(field: str, value_s: float) -> None:
    _require(abs(value_s * 1000.0 - round(value_s * 1000.0)) < 1e-6, field, "must be a whole number of ms", value_s)


def validate(s: Scenario) -> None:
    """Check ranges and consistency; raise :class:`ScenarioError` naming the first bad field."""
    try:
        launch_s = s.epoch.launch_gps_s
    except ValueError:
        raise ScenarioError(
            f"epoch.launch_gps_time: expected ISO 8601 YYYY-MM-DDTHH:MM:SS, got {s.epoch.launch_gps_time!r}"
        ) from None
    _require(launch_s > 0.0, "epoch.launch_gps_time", "must be after 1980-01-06", s.epoch.launch_gps_time)
    _whole_ms("epoch.launch_gps_time", launch_s)
    _require(s.epoch.ephemeris_path.is_file(), "epoch.ephemeris_file", "file not found", str(s.epoch.ephemeris_path))
    _non_negative("window.start_after_launch_s", s.window.start_after_launch_s)
    _whole_ms("window.start_after_launch_s", s.window.start_after_launch_s)
    _positive("window.duration_s", s.window.duration_s)
    lc = s.launch
    _require(-90.0 <= lc.latitude_deg <= 90.0, "launch.latitude_deg", "must be in [-90, 90]", lc.latitude_deg)
    _require(-180.0 <= lc.longitude_deg <= 360.0, "launch.longitude_deg", "must be in [-180, 360]", lc.longitude_deg)
    _require(0.0 < lc.elevation_deg <= 90.0, "launch.elevation_deg", "must be in (0, 90]", lc.elevation_deg)
    _positive("launch.burn_time_s", lc.burn_time_s)
    _positive("launch.thrust_acceleration_m_s2", lc.thrust_acceleration_m_s2)
    rb = s.rigid_body
    j = rb.principal_inertia_kg_m2
    _require(len(j) == 3 and min(j) > 0.0, "rigid_body.principal_inertia_kg_m2", "must be 3 positive values", j)
    _require(j[2] < min(j[0], j[1]), "rigid_body.principal_inertia_kg_m2", "z must be the minor axis", j)
    _require(j[2] <= j[0] + j[1] and j[0] <= j[1] + j[2] and j[1] <= j[0] + j[2],
             "rigid_body.principal_inertia_kg_m2", "violates the triangle inequality", j)
    _positive("rigid_body.spin_rate_hz", rb.spin_rate_hz)
    _require(0.0 <= rb.initial_coning_deg < 90.0, "rigid_body.initial_coning_deg", "must be in [0, 90)", rb.initial_coning_deg)
    _require(-90.0 <= rb.spin_axis_elevation_deg <= 90.0, "rigid_body.spin_axis_elevation_deg",
             "must be in [-90, 90]", rb.spin_axis_elevation_deg)
    _non_negative("rigid_body.dissipation_coefficient_kg_m2_s", rb.dissipation_coefficient_kg_m2_s)
    an = s.antennas
    _require(len(an.ids) >= 1 and len(set(an.ids)) == len(an.ids) and all(an.ids), "antennas.ids",
             "must be distinct non-empty names", an.ids)
    _require(len(an.positions_body_m) == len(an.ids) and all(len(p) == 3 for p in an.positions_body_m),
             "antennas.positions_body_m", "must hold one 3-vector per antenna id", an.positions_body_m)
    _unit_vector("antennas.boresight_body", an.boresight_body)
    _non_negative("antennas.gain_rolloff_db_at_90_deg", an.gain_rolloff_db_at_90_deg)
    _require(0.0 < an.blockage_cutoff_deg <= 180.0, "antennas.blockage_cutoff_deg", "must be in (0, 180]",
             an.blockage_cutoff_deg)
    fe = s.front_end
    _positive("front_end.sample_rate_hz", fe.sample_rate_hz)
    _require(fe.encoding in ENCODINGS, "front_end.encoding", f"must be one of {', '.join(ENCODINGS)}", fe.encoding)
    low_hz = fe.if_frequency_hz - 1.023e6 if fe.encoding == "real" else -abs(fe.if_frequency_hz) - 1.023e6
    high_hz = abs(fe.if_frequency_hz) + 1.023e6
    _require((low_hz >= 0.0 or fe.encoding == "complex") and high_hz <= fe.sample_rate_hz / 2.0,
             "front_end.if_frequency_hz", "puts the C/A main lobe outside the sampled band", fe.if_frequency_hz)
    _positive("front_end.center_frequency_hz", fe.center_frequency_hz)
    _require(fe.bits_per_sample in (1, 2), "front_end.bits_per_sample", "must be 1 or 2", fe.bits_per_sample)
    _positive("front_end.agc_threshold_sigma", fe.agc_threshold_sigma)
    _require(10.0 <= fe.cn0_boresight_dbhz <= 70.0, "front_end.cn0_boresight_dbhz", "must be in [10, 70]",
             fe.cn0_boresight_dbhz)
    ck = s.receiver_clock
    _non_negative("receiver_clock.bias_noise_psd_s2_s", ck.bias_noise_psd_s2_s)
    _non_negative("receiver_clock.drift_noise_psd_s2_s3", ck.drift_noise_psd_s2_s3)
    _require(abs(ck.bias_s) < 1e-3, "receiver_clock.bias_s", "must be below 1 ms in magnitude", ck.bias_s)
    _require(abs(ck.drift_s_s) < 1e-5, "receiver_clock.drift_s_s", "must be below 1e-5 in magnitude", ck.drift_s_s)
    bu = s.bursts
    _require(bu.mode in BURST_MODES, "bursts.mode", f"must be one of {', '.join(BURST_MODES)}", bu.mode)
    _positive("bursts.duration_s", bu.duration_s)
    _positive("bursts.period_s", bu.period_s)
    _whole_ms("bursts.period_s", bu.period_s)
    _require(bu.duration_s <= bu.period_s, "bursts.duration_s", f"must not exceed bursts.period_s = {bu.period_s}",
             bu.duration_s)
    _require(bu.mode == "burst" or bu.duration_s == bu.period_s, "bursts.duration_s",
             "must equal bursts.period_s in continuous mode", bu.duration_s)
    _require(bu.period_s <= s.window.duration_s, "bursts.period_s", f"must not exceed window.duration_s = "
             f"{s.window.duration_s}", bu.period_s)
    _require(bu.duration_s >= 0.002, "bursts.duration_s", "must hold at least 2 code periods (0.002 s)", bu.duration_s)
    _positive("truth.grid_step_s", s.truth.grid_step_s)
    _require(s.truth.grid_step_s <= bu.duration_s, "truth.grid_step_s", "must not exceed bursts.duration_s",
             s.truth.grid_step_s)
    _positive("truth.attitude_rate_hz", s.truth.attitude_rate_hz)
    sr = s.secondary_receiver
    _positive("secondary_receiver.rate_hz", sr.rate_hz)
    _positive("secondary_receiver.position_sigma_m", sr.position_sigma_m)
    _positive("secondary_receiver.velocity_sigma_m_s", sr.velocity_sigma_m_s)
    mg = s.magnetometer
    _positive("magnetometer.rate_hz", mg.rate_hz)
    _positive("magnetometer.noise_sigma_t", mg.noise_sigma_t)
    _non_negative("magnetometer.bias_sigma_t", mg.bias_sigma_t)
    hc = s.hci
    _require(0 <= hc.sensor_id <= 255, "hci.sensor_id", "must be in 0..255", hc.sensor_id)
    _unit_vector("hci.boresight_body", hc.boresight_body)
    _non_negative("hci.horizon_altitude_m", hc.horizon_altitude_m)
    _positive("hci.timing_sigma_s", hc.timing_sigma_s)
    mp = s.multipath
    _require(0.0 <= mp.relative_amplitude < 1.0, "multipath.relative_amplitude", "must be in [0, 1)",
             mp.relative_amplitude)
    _non_negative("multipath.excess_delay_m", mp.excess_delay_m)
    _require(s.seed >= 0, "seed", "must be >= 0", s.seed)
    for f in dataclasses.fields(s.knowledge):
        if f.name != "fixed":
            _non_negative(f"knowledge.{f.name}", getattr(s.knowledge, f.name))
    er = s.errors
    pc = er.phase_centre
    _require(not pc.antex_file or len(pc.antenna_types) == len(an.ids), "errors.phase_centre.antenna_types",
             "must name one ANTEX antenna type per antenna", pc.antenna_types)
    for name in ("pco_horizontal_sigma_m", "unit_to_unit_sigma_m"):
        _non_negative(f"errors.phase_centre.{name}", getattr(pc, name))
    mp2 = er.vehicle_multipath
    _require(0.0 <= mp2.reflection_coefficient < 1.0, "errors.vehicle_multipath.reflection_coefficient",
             "must be in [0, 1)", mp2.reflection_coefficient)
    for i, r in enumerate(mp2.reflectors):
        _require(len(r.point_body_m) == 3, f"errors.vehicle_multipath.reflectors[{i}].point_body_m", "must be a 3-vector",
                 r.point_body_m)
        _unit_vector(f"errors.vehicle_multipath.reflectors[{i}].normal_body", r.normal_body)
        _positive(f"errors.vehicle_multipath.reflectors[{i}].radius_m", r.radius_m)
    rf = er.rf_chains
    band_room_hz = min(abs(fe.if_frequency_hz), fe.sample_rate_hz / 2.0 - abs(fe.if_frequency_hz))
    _require(0.0 < rf.bandwidth_hz <= 2.0 * band_room_hz or fe.encoding == "complex", "errors.rf_chains.bandwidth_hz",
             f"must be in (0, {2.0 * band_room_hz:g}] (the band about the IF inside 0..sample_rate_hz / 2)",
             rf.bandwidth_hz)
    _require(1 <= rf.filter_order <= 12, "errors.rf_chains.filter_order", "must be in 1..12", rf.filter_order)
    _require(abs(rf.differential_group_delay_s) < 1e-6, "errors.rf_chains.differential_group_delay_s",
             "must be below 1 us in magnitude", rf.differential_group_delay_s)
    ef = er.external_field
    _non_negative("errors.external_field.external_sigma_t", ef.external_sigma_t)
    _non_negative("errors.external_field.crustal_sigma_t", ef.crustal_sigma_t)
    _positive("errors.external_field.correlation_length_m", ef.correlation_length_m)
    _non_negative("errors.hci.horizon_variation_m", er.hci.horizon_variation_m)
    _non_negative("errors.oscillator_flicker.h_minus1", er.oscillator_flicker.h_minus1)


def scenario_from_dict(data: Any) -> Scenario:
    """Build and validate a scenario from parsed YAML."""
    scenario = _build(Scenario, data, "")
    validate(scenario)
    return scenario


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read a scenario YAML (default: ``mica_realistic``; a bare shipped name such as
    ``mica_ideal`` is looked up in ``data/scenarios``) and validate it.

    Raises:
        ScenarioError: unreadable file, bad YAML, unknown/missing key or bad value.
    """
    path = Path(path) if path is not None else DEFAULT_SCENARIO
    if path.suffix == "" and path.parent == Path(".") and (SCENARIO_DIR / f"{path}.yaml").is_file():
        path = SCENARIO_DIR / f"{path}.yaml"  # a shipped scenario by name: mica_realistic, mica_ideal
    return scenario_from_dict(read_yaml(path, "scenario"))


def read_yaml(path: Path, what: str, error: type[ValueError] = ScenarioError) -> Any:
    """Parsed YAML of ``path``; an unreadable file or bad YAML is ``error`` in one line naming it."""
    try:
        return yaml_safe.safe_load(path.read_text())
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: invalid YAML: {str(exc).splitlines()[0]}") from None
