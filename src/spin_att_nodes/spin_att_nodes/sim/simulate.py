"""Run a scenario end to end and write the rosbag2 MCAP bag (``spin-att simulate``).

Topics written (docs/architecture.md; log time = header stamp, ROS time: UTC on the Unix epoch,
``io/gpstime.py``; the simulation itself runs in GPS time):

| topic | type | content |
|---|---|---|
| /rf/bursts | spin_att_msgs/RfBurst | 2-bit IF samples, antenna-major, eci epoch = window start |
| /gps/ephemeris | spin_att_msgs/GpsEphemeris | the record per PRN that the simulated orbits use, at the bag start |
| /nav/receiver_state | spin_att_msgs/ReceiverState | secondary receiver, noisy, honest covariance |
| /mag/field | sensor_msgs/MagneticField | body frame, tesla, IGRF + bias + noise |
| /hci/crossings | spin_att_msgs/HorizonCrossing | one per limb crossing, timing noise |
| /truth/attitude | geometry_msgs/QuaternionStamped | frame eci, q of body in eci |
| /truth/angular_velocity | geometry_msgs/Vector3Stamped | body, rad/s |
| /truth/tracks | spin_att_msgs/SatTrack | per burst, antenna, PRN above the Earth limb |
| /truth/diff_phase | spin_att_msgs/DiffPhase | lambda (phi_A - phi_B) incl. line bias, arc_id = burst_index |
| /truth/line_bias | std_msgs/Float64 | the line bias, m |
| /tf | tf2_msgs/TFMessage | eci -> body_truth, from /truth/attitude (``pipeline/frames.py``) |
| /tf_static | tf2_msgs/TFMessage | body -> antenna_<id> (first burst), body -> hci (first crossing) |

Modelled: light-time and Sagnac-corrected ranges to each antenna (lever arm rotated by the
true attitude), satellite clock (af0..af2, relativistic term, TGD) of the broadcast record,
receiver clock with oscillator noise common to both antennas, RHCP wind-up, antenna gain and
body blockage, line bias, 50 bit/s data, thermal noise, AGC and 2-bit quantisation, optional
random-phase multipath; and the error sources of the scenario's ``errors`` blocks: antenna
phase-centre offsets and variations (:mod:`.pattern`, or an ANTEX file), vehicle multipath
(:mod:`.reflections`), each RF chain's band-pass filter and differential group delay
(:func:`.ifgen.band_limit`) and drifting line bias, magnetometer calibration errors, the field
beyond IGRF, horizon variability, HCI misalignment and timing bias, flicker frequency noise
(:mod:`.world`, :mod:`.sensors`, :mod:`.clock`). The truth of the run (inertia, principal-axis
misalignment, spin rate, antenna positions, calibrations ...) is drawn from the scenario's
knowledge (:func:`.world.draw_world`); the bag's metadata (RfBurst antenna positions) carries the
nominal values the team knows. Not modelled: ionosphere and troposphere (common to both
antennas, so absent from the single difference), broadcast-orbit errors (the broadcast record
*is* the true orbit), satellite-dependent transmit power (C/N0 depends only on the
off-boresight angle). Burst stamps and sample times are receiver time (GPS time + the front-end
clock bias, about 1.2 us); sensor and truth stamps are GPS time.

Randomness: independent generators per purpose, each ``default_rng([seed, tag(, burst)])``, so
the same seed gives identical message bytes.
"""
from __future__ import annotations

import dataclasses
import itertools
import os
import shutil
import zlib
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import C_M_S, CA_CHIP_RATE_HZ
from spin_att_nodes.gnss.antex import PhaseCentreModel, read_antex
from spin_att_nodes.gnss.ephemeris import Ephemeris, EphemerisSet, read_rinex_nav, rinex_leap_seconds
from spin_att_nodes.gnss.frames import ecef_to_eci, enu_rotation
from spin_att_nodes.io.bag import BagWriter, read_custom_data
from spin_att_nodes.io.convert import ephemeris_to_msg, gps_s_to_ns, receiver_state_to_msg, rf_burst_to_msg
from spin_att_nodes.io.gpstime import TIME_BASE_KEY, leap_seconds_for
from spin_att_nodes.io.gpstime import gps_to_ros_ns as log_ns
from spin_att_nodes.io.typestore import header, header_float64_cdr, msg_type
from spin_att_nodes.pipeline.frames import FramesStage
from spin_att_nodes.sim.clock import ClockModel
from spin_att_nodes.sim.geometry import BurstSignals, Flight, SignalGeometry
from spin_att_nodes.sim.ifgen import NavBits, band_limit, quantize_burst, synthesize, threads
from spin_att_nodes.sim.pattern import PatchPattern
from spin_att_nodes.sim.rigid_body import MisalignedBody, RigidBodyTruth, initial_state
from spin_att_nodes.sim.scenario import Scenario, ScenarioError, load_scenario
from spin_att_nodes.sim.sensors import hci_crossings, magnetometer, receiver_states, sample_times
from spin_att_nodes.sim.trajectory import Trajectory
from spin_att_nodes.sim.truth import SensorMessage, attitude_msgs, burst_truth, line_bias_msg
from spin_att_nodes.sim.world import World, draw_world

T = TypeVar("T")
Progress = Callable[[Iterable[Any], int, str], Iterable[Any]]
DEFAULT_BAG = Path("bags/cache/mica_realistic_60s")
MARGIN_S = 1.0
"""The attitude, clock and orbit models extend this far beyond the window (clock bias, light time)."""
LOOKAHEAD_BURSTS, LOOKAHEAD_BYTES = 256, 64 * 2**20
"""At most this many bursts (and this many bytes of their samples) are made ahead of the writer."""
AHEAD_THREADS = 2
"""Bursts whose samples are made at once, at most one per core (:func:`.ifgen.threads`; each
burst's samples do not depend on it)."""


def rng_for(seed: int, tag: str, *extra: int) -> np.random.Generator:
    """An independent, reproducible generator for one purpose."""
    return np.random.default_rng([seed, zlib.crc32(tag.encode()), *extra])


def select_ephemerides(sc: Scenario) -> dict[int, Ephemeris]:
    """One healthy record per PRN whose fit interval covers the whole window (nearest toe to its middle).

    Raises:
        ScenarioError: the window lies outside the file's validity, or fewer than 4 PRNs cover it.
    """
    eph_set = EphemerisSet(read_rinex_nav(sc.epoch.ephemeris_path))
    t0 = sc.start_gps_s - MARGIN_S
    t1 = sc.start_gps_s + sc.window.duration_s + MARGIN_S
    first, last = eph_set.span_gps_s()
    name = sc.epoch.ephemeris_path.name
    if t0 < first or t1 > last:
        raise ScenarioError(
            f"epoch.launch_gps_time: window {t0:.0f}..{t1:.0f} GPS s is outside the validity of {name} "
            f"({first:.0f}..{last:.0f} GPS s)"
        )
    out = {}
    for prn in eph_set.prns():
        eph = eph_set.select(prn, 0.5 * (t0 + t1))
        if eph is not None and abs(t0 - eph.toe_gps_s) <= eph.fit_half_s and abs(t1 - eph.toe_gps_s) <= eph.fit_half_s:
            out[prn] = eph
    if len(out) < 4:
        raise ScenarioError(f"epoch.launch_gps_time: only {len(out)} PRNs of {name} are valid over the window")
    return out


def phase_patterns(sc: Scenario, world: World) -> tuple[PhaseCentreModel, ...] | None:
    """Each antenna's true phase-centre model: the ANTEX file's entries, or the parametric patch
    model with the world's unit-to-unit terms; None when ``errors.phase_centre`` is off.

    Raises:
        ScenarioError: the ANTEX file is unreadable or lacks a named antenna type.
    """
    pc = sc.errors.phase_centre
    if not pc.enabled:
        return None
    if not pc.antex_file:
        return tuple(PatchPattern(world.pco_neu_m[a], pc.pcv_low_elevation_m, world.pcv_terms_m[a])
                     for a in range(len(sc.antennas.ids)))
    try:
        entries = read_antex(pc.antex_file)
    except ValueError as exc:
        raise ScenarioError(f"errors.phase_centre.antex_file: {exc}") from None
    missing = [t for t in pc.antenna_types if t not in entries]
    if missing:
        raise ScenarioError(f"errors.phase_centre.antenna_types: {', '.join(missing)} not in {pc.antex_file}")
    return tuple(entries[t] for t in pc.antenna_types)


def build_flight(sc: Scenario) -> Flight:
    """The drawn world, trajectory, attitude (from the scenario's initial state at the window
    start, about the true principal axes) and clock."""
    world = draw_world(sc)
    trajectory = Trajectory(sc.launch)
    end_after_launch = sc.window.start_after_launch_s + sc.window.duration_s + MARGIN_S
    if end_after_launch > trajectory.flight_time_s:
        raise ScenarioError(
            f"window.duration_s: the window ends {end_after_launch:.1f} s after launch, after impact "
            f"at {trajectory.flight_time_s:.1f} s"
        )
    rb = sc.rigid_body
    lat, lon = np.radians(sc.launch.latitude_deg), np.radians(sc.launch.longitude_deg)
    az, el = np.radians(rb.spin_axis_azimuth_deg), np.radians(rb.spin_axis_elevation_deg)
    h_enu = np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    h_eci = ecef_to_eci(enu_rotation(lat, lon).T @ h_enu, 0.0, 0.0)  # eci = ecef at the window start
    q0, omega0 = initial_state(
        world.inertia_kg_m2, world.spin_rate_hz, np.radians(rb.initial_coning_deg), h_eci,
        np.radians(rb.initial_spin_phase_deg),
    )
    # (q0, omega0) hold at the window start; the models extend MARGIN_S before it
    c = rb.dissipation_coefficient_kg_m2_s if rb.dissipation_enabled else 0.0
    back = RigidBodyTruth(0.0, -MARGIN_S, q0, omega0, world.inertia_kg_m2, c)
    q_m, w_m = back.state(np.array([-MARGIN_S]))
    principal = RigidBodyTruth(-MARGIN_S, sc.window.duration_s + MARGIN_S, q_m[0], w_m[0], world.inertia_kg_m2, c)
    clock_cfg = dataclasses.replace(sc.receiver_clock, bias_noise_psd_s2_s=world.bias_noise_psd_s2_s,
                                    drift_noise_psd_s2_s3=world.drift_noise_psd_s2_s3)
    clock = ClockModel(clock_cfg, 0.0, sc.window.duration_s, rng_for(sc.seed, "clock"), world.h_minus1)
    return Flight(sc, world, trajectory, MisalignedBody(principal, world.body_from_principal), clock,
                  phase_patterns(sc, world))


def _identity(items: Iterable[T], total: int, desc: str) -> Iterable[T]:
    return items


def _sensor_messages(sc: Scenario, flight: Flight, start_ns: int) -> list[SensorMessage]:
    """Every non-RF, non-track message of the window as ``(log_ns, topic, typename, msg, cdr)``
    (:data:`.truth.SensorMessage`; the many fixed-layout ones as CDR bytes alone)."""
    def t_ns(t_s: float) -> int:
        return start_ns + gps_s_to_ns(float(t_s))

    out: list[SensorMessage] = []
    rs = receiver_states(flight, sc.secondary_receiver, sc.window.duration_s, rng_for(sc.seed, "receiver"))
    for i, t in enumerate(rs.t_s):
        out.append((t_ns(t), "/nav/receiver_state", "spin_att_msgs/msg/ReceiverState", receiver_state_to_msg(
            t_ns(t), rs.position_ecef_m[i], rs.velocity_ecef_m_s[i], rs.clock_bias_s[i], rs.clock_drift_s_s[i],
            rs.position_covariance_m2, rs.velocity_covariance_m2_s2), None))
    mag = magnetometer(flight, sc.magnetometer, sc.window.duration_s, sc.start_gps_s, rng_for(sc.seed, "mag"))
    cov = mag.covariance_t2.reshape(-1).astype(float)
    mag_ns = [t_ns(t) for t in mag.t_s]
    values = np.hstack([mag.field_body_t, np.broadcast_to(cov, (len(mag_ns), len(cov)))])
    mag_cdr = header_float64_cdr(np.array([log_ns(t) for t in mag_ns], dtype=np.int64), "body", values)
    out.extend((t, "/mag/field", "sensor_msgs/msg/MagneticField", None, data)
               for t, data in zip(mag_ns, mag_cdr, strict=True))
    hci = hci_crossings(flight, sc.window.duration_s, rng_for(sc.seed, "hci"))
    hci_cls = msg_type("spin_att_msgs/msg/HorizonCrossing")
    bore = np.asarray(sc.hci.boresight_body, dtype=float) / np.linalg.norm(sc.hci.boresight_body)
    for t, falling in zip(hci.t_s, hci.space_to_earth, strict=True):
        out.append((t_ns(t), "/hci/crossings", "spin_att_msgs/msg/HorizonCrossing", hci_cls(
            header=header(t_ns(t), "body"), sensor_id=sc.hci.sensor_id, edge=0 if falling else 1,
            boresight_body=bore, timing_sigma_s=sc.hci.timing_sigma_s), None))
    t_att = sample_times(sc.window.duration_s, sc.truth.attitude_rate_hz, include_end=True)
    q, w = flight.attitude(t_att)
    out.extend(attitude_msgs([t_ns(t) for t in t_att], q, w))
    out.sort(key=lambda m: m[0])
    return out


def simulate(sc: Scenario, out_path: str | Path, progress: Progress = _identity) -> dict[str, int]:
    """Simulate the scenario's window into a new bag at ``out_path``; returns message counts per topic.

    Raises:
        ScenarioError: the scenario does not fit the ephemeris or the flight.
        BagError: ``out_path`` already exists.
    """
    ephemerides = select_ephemerides(sc)
    flight = build_flight(sc)
    start_ns = gps_s_to_ns(sc.start_gps_s)
    offsets = sc.burst_starts_rel_s
    geometry = SignalGeometry(flight, ephemerides, start_ns, offsets)
    nav_bits = NavBits(sc.seed, sc.start_gps_s - 2.0, sc.start_gps_s + sc.window.duration_s + 2.0, sorted(ephemerides))
    fe = sc.front_end
    complex_samples = fe.encoding == "complex"
    multipath = ((sc.multipath.relative_amplitude, sc.multipath.excess_delay_m / C_M_S * CA_CHIP_RATE_HZ)
                 if sc.multipath.enabled else None)
    positions = np.asarray(sc.antennas.positions_body_m, dtype=float)  # nominal: what the team surveyed
    baseline_true = flight.world.antenna_positions_body_m[0] - flight.world.antenna_positions_body_m[1]
    rf = sc.errors.rf_chains
    chain_delays_s = np.arange(len(sc.antennas.ids), dtype=float) * rf.differential_group_delay_s
    next_small = 0
    small: list[SensorMessage] = []  # what the finally block writes out if making them fails
    frames = FramesStage()

    def write(topic: str, typename: str, msg: Any, log_time_ns: int, data: bytes | None = None) -> None:
        if data is None:
            bag.write(topic, typename, msg, log_time_ns)
        else:
            bag.write_raw(topic, typename, data, log_time_ns)
        if topic in frames.input_topics:
            for out in frames.on_message(topic, msg, log_time_ns):
                bag.write(out.topic, out.typename, out.msg, out.log_time_ns)

    def rf_samples(burst: BurstSignals) -> NDArray[np.int8]:
        """The quantised samples of one burst (their kernels release the GIL)."""
        raw = synthesize(burst.pieces, len(sc.antennas.ids), burst.n_samples, fe.sample_rate_hz,
                         fe.if_frequency_hz, burst.stamp_ns // 1_000_000, nav_bits, complex_samples,
                         rng_for(sc.seed, "if", burst.burst_index), multipath)
        if rf.enabled:
            raw = band_limit(raw, fe.sample_rate_hz, fe.if_frequency_hz, rf.bandwidth_hz, rf.filter_order,
                             chain_delays_s)
        return quantize_burst(raw, fe.bits_per_sample, fe.agc_threshold_sigma)

    # The bursts' samples are made in AHEAD_THREADS threads (one per core at most), up to `lookahead`
    # bursts ahead of the writer (a burst's serial steps, noise and quantiser, overlap the next
    # burst's parallel ones): meanwhile this thread makes the sensor messages and then writes burst
    # after burst.
    lookahead = max(1, min(LOOKAHEAD_BURSTS, LOOKAHEAD_BYTES // (len(sc.antennas.ids) * sc.samples_per_burst
                                                                  * (2 if complex_samples else 1))))
    queue: deque[tuple[BurstSignals, Future[NDArray[np.int8]]]] = deque()
    to_start = iter(range(len(offsets)))
    with BagWriter(out_path) as bag, ThreadPoolExecutor(max_workers=min(AHEAD_THREADS, threads())) as ahead:

        def fill() -> None:
            for k in itertools.islice(to_start, lookahead - len(queue)):
                burst = geometry.burst(k)
                queue.append((burst, ahead.submit(rf_samples, burst)))

        try:
            fill()
            small = _sensor_messages(sc, flight, start_ns)
            path = sc.epoch.ephemeris_path
            _, bag.leap_seconds_source = leap_seconds_for(start_ns, rinex_leap_seconds(path), path.name)
            for prn in sorted(ephemerides):
                write("/gps/ephemeris", "spin_att_msgs/msg/GpsEphemeris", ephemeris_to_msg(ephemerides[prn]),
                      log_ns(start_ns))
            write("/truth/line_bias", "std_msgs/msg/Float64", line_bias_msg(sc.antennas.line_bias_m), log_ns(start_ns))
            for k in progress(range(len(offsets)), len(offsets), "simulate"):
                burst, samples = queue.popleft()
                fill()
                while next_small < len(small) and small[next_small][0] <= burst.stamp_ns:
                    t, topic, typename, msg, data = small[next_small]
                    write(topic, typename, msg, log_ns(t), data)
                    next_small += 1
                tracks, diffs = burst_truth(sc, burst, nav_bits, baseline_true)
                write("/rf/bursts", "spin_att_msgs/msg/RfBurst", rf_burst_to_msg(
                    burst.stamp_ns, k, sc.start_gps_s, fe.sample_rate_hz, fe.center_frequency_hz,
                    fe.if_frequency_hz, fe.bits_per_sample, list(sc.antennas.ids), positions, samples.result()),
                    log_ns(burst.stamp_ns))
                for msg in tracks:
                    write("/truth/tracks", "spin_att_msgs/msg/SatTrack", msg, log_ns(burst.stamp_ns))
                for msg in diffs:
                    write("/truth/diff_phase", "spin_att_msgs/msg/DiffPhase", msg, log_ns(burst.stamp_ns))
        finally:
            for _, samples in queue:
                samples.cancel()
            for t, topic, typename, msg, data in small[next_small:]:
                write(topic, typename, msg, log_ns(t), data)
        return dict(bag.counts)


def simulate_in_place(sc: Scenario, path: str | Path, progress: Progress = _identity) -> dict[str, int]:
    """:func:`simulate` into ``path``, replacing it only once the new bag is complete.

    The bag is written as ``<parent>/.<name>.tmp<pid>/<name>`` and then moved, so its files carry
    their final names (rosbags names the .mcap after the directory) and ``path`` never holds a
    half-written bag.
    """
    path = Path(path)
    staging = path.with_name(f".{path.name}.tmp{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        counts = simulate(sc, staging / path.name, progress)
        shutil.rmtree(path, ignore_errors=True)
        (staging / path.name).rename(path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return counts


def ensure_default_bag(path: str | Path = DEFAULT_BAG, progress: Progress | None = None) -> Path:
    """The default 60 s MICA-like bag (``mica_realistic``, its seed) at ``path``, simulated if missing."""
    path = Path(path)
    if (path / "metadata.yaml").is_file() and TIME_BASE_KEY in read_custom_data(path):
        return path  # (a cached bag without the time base record is from before ROS-time stamps: redone)
    if progress is None:
        from spin_att_nodes.cli._progress import progress as bar
        progress = bar
    simulate_in_place(load_scenario(), path, progress)
    return path
