"""Truth messages: per-burst SatTrack and DiffPhase from the signal polynomials, attitude, line bias.

The track truth evaluates the very polynomials the IF samples were made from (:mod:`.ifgen`),
on a grid ``t_rel = 0, step, 2 step, ...`` up to the last sample of the burst:

* ``carrier_phase_cycles`` = ``phi(t)`` (the samples are ``a d c cos(2 pi f_IF t_rel + 2 pi phi)``,
  receiver clock, wind-up and line bias included), ``doppler_hz`` = ``dphi/dt``,
  ``doppler_rate_hz_s`` = ``d^2 phi / dt^2``, ``code_phase_chips`` in [0, 1023), ``data_bits``
  the navigation bit at each time (bit edges fall on code epochs, where ``code_phase_chips``
  wraps, so a grid point gives the bit of its whole code period), ``amplitude`` the signal amplitude in units of the thermal
  noise sigma (before quantisation) and ``cn0_dbhz`` the pre-quantisation C/N0 at mid-burst.
  Sigma fields are zeros. A PRN above the Earth limb whose line of sight is blocked by the
  body gets ``STATUS_NOT_DETECTED`` with the reason, amplitude 0, and the same histories.
* DiffPhase: ``lambda (phi_A - phi_B)`` (line bias included) for every PRN both antennas see,
  ``arc_id = burst_index`` (every burst is a new arc: the gap breaks phase continuity).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import CA_CODE_LENGTH, LAMBDA_L1_M
from spin_att_nodes.io.gpstime import gps_to_ros_ns
from spin_att_nodes.io.typestore import header, header_float64_cdr, msg_type, ros_header
from spin_att_nodes.sim.geometry import BurstSignals
from spin_att_nodes.sim.ifgen import NavBits, SignalPiece, bit_index
from spin_att_nodes.sim.scenario import Scenario

Array = NDArray[np.float64]
SAT_TRACK = "spin_att_msgs/msg/SatTrack"
DIFF_PHASE = "spin_att_msgs/msg/DiffPhase"
QUATERNION_STAMPED = "geometry_msgs/msg/QuaternionStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
FLOAT64 = "std_msgs/msg/Float64"
STATUS_TRACKED = 0
SensorMessage = tuple[int, str, str, Any, bytes | None]
"""``(log time GPS ns, topic, typename, message or None, its CDR bytes or None)``: at least one given."""
STATUS_NOT_DETECTED = 2


def truth_grid(n_samples: int, sample_rate_hz: float, step_s: float) -> Array:
    """Truth times relative to the burst stamp: 0, step, ... up to the last sample time."""
    last = (n_samples - 1) / sample_rate_hz
    return np.arange(int(np.floor(last / step_s + 1e-9)) + 1, dtype=np.float64) * step_s


def _horner(coef: Array, x: Array) -> Array:
    """``numpy.polyval`` with a polynomial per point (``coef`` ``(..., degree + 1)`` at ``x`` ``(...)``):
    the same operations in the same order, so the same values bit for bit."""
    y = np.zeros_like(x)
    for j in range(coef.shape[-1]):
        y = y * x + coef[..., j]
    return y


def _piece_values(pieces: list[list[SignalPiece]], t_rel: Array, sample_rate_hz: float) -> dict[str, Array]:
    """Evaluate each (antenna, PRN)'s pieces on ``t_rel``, each time from the piece holding it, all
    at once: ``(len(pieces), len(t_rel))`` per quantity, bit for bit :class:`SignalPiece`'s methods
    (``numpy.polyder``'s coefficients, ``numpy.polyval``'s Horner steps)."""
    flat = [p for pcs in pieces for p in pcs]
    first = np.cumsum([0] + [len(pcs) for pcs in pieces[:-1]])
    which = np.stack([
        f + np.clip(np.searchsorted(np.array([p.n0 for p in pcs]) / sample_rate_hz, t_rel, side="right") - 1,
                    0, len(pcs) - 1)
        for f, pcs in zip(first, pieces, strict=True)
    ])
    t_mid, half = (np.array([getattr(p, k) for p in flat])[which] for k in ("t_mid_s", "half_s"))
    phase_int, amp = (np.array([getattr(p, k) for p in flat])[which] for k in ("phase_int_cycles", "amplitude"))
    phase_coef, chip_coef = (np.array([getattr(p, k) for p in flat])[which] for k in ("phase_coef", "chip_coef"))
    n = phase_coef.shape[-1] - 1
    d1 = phase_coef[..., :-1] * np.arange(n, 0, -1)
    d2 = d1[..., :-1] * np.arange(n - 1, 0, -1)
    x = (t_rel - t_mid) / half
    return {
        "phase_int": phase_int,
        "phase_frac": (phase_int + _horner(phase_coef, x)) - phase_int,
        "doppler": _horner(d1, x) / half,
        "rate": _horner(d2, x) / half**2,
        "chips": _horner(chip_coef, x),
        "amp": amp,
    }


def burst_truth(
    sc: Scenario, burst: BurstSignals, nav_bits: NavBits, baseline_body_m: Array
) -> tuple[list[Any], list[Any]]:
    """``(SatTrack messages, DiffPhase messages)`` of one burst; ``baseline_body_m`` is the true
    ``r_A - r_B`` (the drawn antenna positions, not the nominal ones)."""
    fs = sc.front_end.sample_rate_hz
    t_rel = truth_grid(burst.n_samples, fs, sc.truth.grid_step_s)
    zeros = np.zeros(len(t_rel))
    stamp_ms = burst.stamp_ns // 1_000_000
    by_key: dict[tuple[int, int], list[SignalPiece]] = {}
    for p in burst.pieces:
        by_key.setdefault((p.antenna, p.prn), []).append(p)
    stacked = _piece_values(list(by_key.values()), t_rel, fs)
    values = {key: {k: v[i] for k, v in stacked.items()} for i, key in enumerate(by_key)}
    track_cls = msg_type(SAT_TRACK)
    tracks = []
    for (a, prn), info in sorted(burst.info.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        v = values[(a, prn)]
        bits = nav_bits.bits(prn, bit_index(stamp_ms, v["chips"])).astype(np.int8)
        tracks.append(track_cls(
            header=header(burst.stamp_ns, sc.antennas.ids[a]),
            burst_index=burst.burst_index,
            antenna_id=sc.antennas.ids[a],
            prn=prn,
            status=STATUS_TRACKED if info.visible else STATUS_NOT_DETECTED,
            status_reason=info.reason,
            cn0_dbhz=info.cn0_dbhz if info.visible else 0.0,
            t_rel_s=t_rel,
            carrier_phase_cycles=v["phase_int"] + v["phase_frac"],
            carrier_phase_sigma_cycles=zeros,
            doppler_hz=v["doppler"],
            doppler_sigma_hz=zeros,
            doppler_rate_hz_s=v["rate"],
            doppler_rate_sigma_hz_s=zeros,
            code_phase_chips=np.remainder(v["chips"], CA_CODE_LENGTH),
            code_phase_sigma_chips=zeros,
            amplitude=v["amp"],
            amplitude_sigma=zeros,
            data_bits=bits,
        ))
    diffs = []
    if len(sc.antennas.ids) >= 2:
        base = np.asarray(baseline_body_m, dtype=float)
        diff_cls = msg_type(DIFF_PHASE)
        for prn in sorted(burst.los_eci):
            ia, ib = burst.info.get((0, prn)), burst.info.get((1, prn))
            if ia is None or ib is None or not (ia.visible and ib.visible):
                continue
            va, vb = values[(0, prn)], values[(1, prn)]
            cycles = (va["phase_int"] - vb["phase_int"]) + (va["phase_frac"] - vb["phase_frac"])
            diffs.append(diff_cls(
                header=header(burst.stamp_ns, "eci"),
                burst_index=burst.burst_index,
                prn=prn,
                antenna_a=sc.antennas.ids[0],
                antenna_b=sc.antennas.ids[1],
                baseline_body_m=base.astype(float),
                arc_id=burst.burst_index,
                eci_epoch_gps_s=sc.start_gps_s,
                wavelength_m=LAMBDA_L1_M,
                t_rel_s=t_rel,
                single_diff_range_m=LAMBDA_L1_M * cycles,
                sigma_m=zeros,
                los_eci=burst.los_eci[prn].astype(float),
                half_cycle_corrected=False,
                status_reason="",
            ))
    return tracks, diffs


def attitude_msgs(t_ns: list[int], q: Array, omega_body: Array) -> list[SensorMessage]:
    """/truth/attitude and /truth/angular_velocity as ``(log_ns, topic, typename, msg, cdr)``
    (GPS times ``t_ns``): the attitude with its message (the frames stage reads it), the angular
    velocity as CDR bytes alone."""
    q_cls, qs_cls = msg_type("geometry_msgs/msg/Quaternion"), msg_type(QUATERNION_STAMPED)
    t_ros = np.array([gps_to_ros_ns(t) for t in t_ns], dtype=np.int64)
    q_cdr = header_float64_cdr(t_ros, "eci", q)
    w_cdr = header_float64_cdr(t_ros, "body", omega_body)
    out: list[SensorMessage] = []
    for t, t_r, qi, q_data, w_data in zip(t_ns, t_ros, q, q_cdr, w_cdr, strict=True):
        out.append((t, "/truth/attitude", QUATERNION_STAMPED, qs_cls(
            header=ros_header(int(t_r), "eci"),
            quaternion=q_cls(x=float(qi[0]), y=float(qi[1]), z=float(qi[2]), w=float(qi[3]))), q_data))
        out.append((t, "/truth/angular_velocity", VECTOR3_STAMPED, None, w_data))
    return out


def line_bias_msg(line_bias_m: float) -> Any:
    """/truth/line_bias: ``lambda (phi_A - phi_B)`` constant part, m."""
    return msg_type(FLOAT64)(data=float(line_bias_m))
