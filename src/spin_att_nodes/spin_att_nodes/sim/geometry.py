"""Per-burst signal geometry: delays, carrier phases and amplitudes at every antenna and PRN.

Time inside the simulator is seconds since the window start ``t_s`` (= the ECI epoch, a whole
millisecond), so small floats keep sub-nanosecond resolution; the broadcast orbit is evaluated
in seconds of its own GPS week (an ephemeris copy with ``week = 0``), for the same reason.

For a sample taken at receiver time ``t`` (receiver clock bias ``dt_rx(t)``, true time
``t - dt_rx``), antenna ``i`` sits at ``r_cm + R_ecef_eci R(q) r_i_body`` and the signal it
receives left the satellite at the light-time solution (Sagnac-corrected,
:func:`spin_att_nodes.gnss.ephemeris.light_time_solution`). The apparent delay
``tau = range / c + dt_rx - dt_sv`` drives code, data and carrier (:mod:`.ifgen`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.constants import C_M_S, F_L1_HZ, LAMBDA_L1_M, SECONDS_PER_WEEK
from spin_att_nodes.earth.horizon import ray_min_altitude_m
from spin_att_nodes.gnss.antex import PhaseCentreModel, range_error_m
from spin_att_nodes.gnss.ephemeris import Ephemeris, light_time_solution
from spin_att_nodes.gnss.frames import ecef_to_eci, eci_to_ecef
from spin_att_nodes.sim import antennas as ant
from spin_att_nodes.sim.clock import ClockModel
from spin_att_nodes.sim.ifgen import (
    SignalPiece,
    amplitude_for_cn0,
    fit_pieces,
    lobatto_nodes,
    piece_bounds,
    piece_span,
    ray_phase_coef,
)
from spin_att_nodes.sim.reflections import reflect
from spin_att_nodes.sim.rigid_body import MisalignedBody
from spin_att_nodes.sim.scenario import Scenario
from spin_att_nodes.sim.trajectory import Trajectory
from spin_att_nodes.sim.world import World

Array = NDArray[np.float64]
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Flight:
    """The true motion: centre of mass, attitude and receiver clock, on window time ``t_s``."""

    scenario: Scenario
    world: World
    trajectory: Trajectory
    body: MisalignedBody
    clock: ClockModel
    patterns: tuple[PhaseCentreModel, ...] | None
    """Each antenna's phase-centre model (None: ideal phase centres at the antenna positions)."""

    def line_bias_m(self, t_s: Array) -> Array:
        """Antenna 0's chain phase offset relative to antenna 1 (drifting with temperature), m."""
        rf = self.scenario.errors.rf_chains
        drift = rf.line_bias_drift_m_s if rf.enabled else 0.0
        return self.scenario.antennas.line_bias_m + drift * np.asarray(t_s, dtype=float)

    def com_ecef(self, t_s: Array) -> tuple[Array, Array]:
        """Centre-of-mass ECEF position (m) and velocity (m/s)."""
        return self.trajectory.state_ecef(self.scenario.window.start_after_launch_s + np.asarray(t_s))

    def com_eci(self, t_s: Array) -> tuple[Array, Array]:
        """Centre-of-mass ECI position (m) and inertial velocity (m/s)."""
        start = self.scenario.window.start_after_launch_s
        return self.trajectory.state_eci(start + np.asarray(t_s), start)

    def attitude(self, t_s: Array) -> tuple[Array, Array]:
        """``(q_body_eci (N, 4), omega_body (N, 3))``."""
        return self.body.state(t_s)

    def antennas_ecef(self, t_s: Array, q: Array) -> Array:
        """Antenna positions in ECEF, shape (n_antennas, N, 3), m."""
        r_cm = self.com_ecef(t_s)[0]
        out = []
        for r_b in self.world.antenna_positions_body_m:
            arm_eci = quat.rotate_body_to_eci(q, r_b)
            out.append(r_cm + eci_to_ecef(arm_eci, t_s, 0.0))
        return np.stack(out)


@dataclass(frozen=True)
class TrackInfo:
    """Visibility of one PRN at one antenna in one burst."""

    visible: bool
    reason: str
    off_boresight_deg: float
    cn0_dbhz: float


@dataclass
class BurstSignals:
    """Everything needed to synthesise one burst and to write its truth."""

    burst_index: int
    stamp_ns: int
    offset_s: float
    """Burst start relative to the window start (receiver time), s."""
    n_samples: int
    pieces: list[SignalPiece]
    info: dict[tuple[int, int], TrackInfo]
    """(antenna, prn) -> visibility; every PRN above the Earth limb appears for every antenna."""
    los_eci: dict[int, Array]
    """prn -> unit line of sight (centre of mass -> satellite) in eci at mid-burst."""


def week_ephemeris(eph: Ephemeris) -> Ephemeris:
    """The same record with ``week = 0``, to be evaluated at seconds of its own week."""
    return dataclasses.replace(eph, week=0)


class SignalGeometry:
    """Geometry of every burst of the window, computed at once (vectorised over all nodes).

    ``offsets_s`` are the burst starts relative to the window start (receiver time); the
    wind-up is unwrapped along the whole node sequence, so it follows the spin continuously.
    """

    def __init__(self, flight: Flight, ephemerides: dict[int, Ephemeris], start_ns: int, offsets_s: list[float]) -> None:
        self.flight = flight
        sc = self.scenario = flight.scenario
        self.start_ns = int(start_ns)
        self.offsets_s = list(offsets_s)
        eph = {prn: week_ephemeris(e) for prn, e in ephemerides.items()}
        week_offset = {
            prn: (self.start_ns - int(e.week) * int(SECONDS_PER_WEEK) * NS_PER_S) / NS_PER_S
            for prn, e in ephemerides.items()
        }
        an = sc.antennas
        boresight = np.asarray(an.boresight_body, dtype=float) / np.linalg.norm(an.boresight_body)
        mp = sc.errors.vehicle_multipath
        reflectors = mp.reflectors if mp.enabled else ()
        fs = sc.front_end.sample_rate_hz
        self.n_samples = sc.samples_per_burst
        self.bounds = piece_bounds(self.n_samples, fs)
        self.node_x = lobatto_nodes()
        n_nodes = len(self.node_x)
        t_piece = np.concatenate([
            0.5 * (n0 + n1 - 1) / fs + 0.5 * (n1 - 1 - n0) / fs * self.node_x for n0, n1 in self.bounds
        ])
        offsets = np.asarray(self.offsets_s, dtype=float)
        t_rcv = (offsets[:, None] + t_piece[None, :]).reshape(-1)  # (bursts * pieces * nodes,)
        bias = flight.clock.bias_s(t_rcv)
        t_true = t_rcv - bias
        line_bias_cycles = flight.line_bias_m(t_true) / LAMBDA_L1_M
        q, _ = flight.attitude(t_true)
        rx = flight.antennas_ecef(t_true, q)
        rx_x = eci_to_ecef(quat.rotate_body_to_eci(q, np.array([1.0, 0.0, 0.0])), t_true, 0.0)
        rx_y = eci_to_ecef(quat.rotate_body_to_eci(q, np.array([0.0, 1.0, 0.0])), t_true, 0.0)
        n_b, n_p = len(offsets), len(self.bounds)
        shape = (n_b, n_p, n_nodes)
        # Earth blockage and line of sight from the centre of mass at mid-burst
        t_mid = offsets + 0.5 * (self.n_samples - 1) / fs
        r_cm_mid = flight.com_ecef(t_mid)[0]
        r_cm_eci_mid = flight.com_eci(t_mid)[0]
        self.tau_s: dict[tuple[int, int], Array] = {}
        self.phi_cycles: dict[tuple[int, int], Array] = {}
        self.off_rad: dict[tuple[int, int], Array] = {}
        self.rays: dict[tuple[int, int], list[tuple[Array, Array]]] = {}
        """(antenna, prn) -> per reflector (relative amplitude, excess path m), each of ``shape``."""
        bounds = np.array(self.bounds, dtype=np.int64)
        self.piece_t_mid_s, self.piece_half_s = piece_span(bounds[:, 0], bounds[:, 1], fs)
        t_nodes = self.piece_t_mid_s[:, None] + self.piece_half_s[:, None] * self.node_x
        self.fits: dict[tuple[int, int], tuple[Array, Array, Array]] = {}
        """(antenna, prn) -> the pieces' :func:`.ifgen.fit_pieces`, of ``(n_bursts, n_pieces)``."""
        self.ray_coefs: dict[tuple[int, int], list[Array]] = {}
        """(antenna, prn) -> per reflector its :func:`.ifgen.ray_phase_coef`, ``(n_bursts, n_pieces, 5)``."""
        self.above_limb: dict[int, NDArray[np.bool_]] = {}
        self.los_eci: dict[int, Array] = {}
        for prn in sorted(eph):
            lt_mid = light_time_solution(eph[prn], r_cm_mid, week_offset[prn] + t_mid)
            self.above_limb[prn] = ray_min_altitude_m(r_cm_mid, lt_mid.sat_ecef_m) > 0.0
            if not np.any(self.above_limb[prn]):
                continue
            self.los_eci[prn] = _unit(ecef_to_eci(lt_mid.sat_ecef_m, t_mid, 0.0) - r_cm_eci_mid)
            for a in range(len(an.ids)):
                lt = light_time_solution(eph[prn], rx[a], week_offset[prn] + t_true)
                tau = lt.range_m / C_M_S + bias - lt.sat_clock_s
                los_ecef = _unit(lt.sat_ecef_m - rx[a])
                los_body = quat.rotate_eci_to_body(q, ecef_to_eci(los_ecef, t_true, 0.0))
                wu = np.unwrap(ant.windup_rad(-los_ecef, rx_x, rx_y, lt.sat_ecef_m, lt.sat_vel_ecef_m_s))
                phi = -F_L1_HZ * tau - wu / (2.0 * np.pi) + (line_bias_cycles if a == 0 else 0.0)
                if flight.patterns is not None:
                    phi -= range_error_m(flight.patterns[a], los_body, boresight) / LAMBDA_L1_M
                self.rays[(a, prn)] = []
                for refl in reflectors:
                    ray = reflect(flight.world.antenna_positions_body_m[a], los_body, refl, mp.reflection_coefficient,
                                  boresight, an.gain_rolloff_db_at_90_deg)
                    self.rays[(a, prn)].append((ray.relative_amplitude.reshape(shape), ray.excess_path_m.reshape(shape)))
                self.ray_coefs[(a, prn)] = [ray_phase_coef(self.node_x, path / C_M_S) for _, path in self.rays[(a, prn)]]
                self.fits[(a, prn)] = fit_pieces(self.node_x, t_nodes, tau.reshape(shape), phi.reshape(shape))
                self.tau_s[(a, prn)] = tau.reshape(shape)
                self.phi_cycles[(a, prn)] = phi.reshape(shape)
                self.off_rad[(a, prn)] = ant.off_boresight_rad(los_body, boresight).reshape(shape)

    def burst(self, burst_index: int) -> BurstSignals:
        """Signal polynomials and visibility of one burst."""
        sc = self.scenario
        fs = sc.front_end.sample_rate_hz
        mid_node = len(self.node_x) // 2  # the node set is symmetric and odd: its middle node is the centre
        mid_piece = len(self.bounds) // 2
        cutoff_deg = sc.antennas.blockage_cutoff_deg
        complex_samples = sc.front_end.encoding == "complex"
        pieces: list[SignalPiece] = []
        info: dict[tuple[int, int], TrackInfo] = {}
        los: dict[int, Array] = {}
        b = burst_index
        for (a, prn), (phase_int, phase_coef, chip_coef) in self.fits.items():
            if not self.above_limb[prn][burst_index]:
                continue
            los[prn] = self.los_eci[prn][burst_index]
            off_deg = np.degrees(self.off_rad[(a, prn)][burst_index, :, mid_node])
            cn0 = sc.front_end.cn0_boresight_dbhz + ant.gain_db(np.radians(off_deg), sc.antennas.gain_rolloff_db_at_90_deg)
            amp = np.where(off_deg > cutoff_deg, 0.0, amplitude_for_cn0(cn0, fs, complex_samples))
            for i, (n0, n1) in enumerate(self.bounds):
                rays = tuple((float(rel[b, i, mid_node]), coef[b, i])
                             for (rel, _), coef in zip(self.rays[(a, prn)], self.ray_coefs[(a, prn)], strict=True)
                             if rel[b, i, mid_node] > 0.0)
                pieces.append(SignalPiece(prn, a, n0, n1, float(self.piece_t_mid_s[i]), float(self.piece_half_s[i]),
                                          float(phase_int[b, i]), phase_coef[b, i], chip_coef[b, i], float(amp[i]), rays))
            blocked = bool(off_deg[mid_piece] > cutoff_deg)
            reason = (f"blocked by the body: {off_deg[mid_piece]:.1f} deg off boresight > cutoff "
                      f"{cutoff_deg:g} deg") if blocked else ""
            info[(a, prn)] = TrackInfo(not blocked, reason, float(off_deg[mid_piece]), float(cn0[mid_piece]))
        offset_s = self.offsets_s[burst_index]
        stamp_ns = self.start_ns + round(offset_s * 1000.0) * 1_000_000
        return BurstSignals(burst_index, stamp_ns, offset_s, self.n_samples, pieces, info, los)


def _unit(v: Array) -> Array:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
