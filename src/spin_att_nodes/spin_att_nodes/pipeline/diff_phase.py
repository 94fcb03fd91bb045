"""The diff_phase stage: smoothed tracks of antennas A and B -> single differences (Eq. 9).

| topic | type | direction | meaning |
|---|---|---|---|
| ``/gnss/tracks`` | spin_att_msgs/SatTrack | in | smoothed phase per burst, antenna, PRN |
| ``/gps/ephemeris`` | spin_att_msgs/GpsEphemeris | in | broadcast orbits (lines of sight) |
| ``/nav/receiver_state`` | spin_att_msgs/ReceiverState | in | secondary receiver position (lines of sight) |
| ``/gnss/diff_phase`` | spin_att_msgs/DiffPhase | out | one per burst and PRN tracked at both antennas |

Per burst and PRN with a TRACKED track at both ``antenna_a`` and ``antenna_b``: the single
difference ``lambda (phi_A - phi_B)`` on the common samples with its sigma, the half-cycle
repair of :mod:`spin_att_nodes.attitude.diff_phase`, and the unit line of sight at mid-burst in
``eci``. Every burst and PRN is its own arc (``arc_id = burst_index``): the data gap breaks the
phase continuity. A message that cannot be made usable (no ephemeris, no common samples) is
still published with ``status_reason`` set and NaN line of sight, so downstream can count it.

The rocket position at mid-burst is the secondary receiver's path through its navigation
solutions (:class:`spin_att_nodes.gnss.receiver_path.ReceiverPath`, as the tracker aids with).
``eci`` is the frame that coincides with ECEF at ``eci_epoch_gps_s``; the default (< 0) takes
the stamp of the first track's burst, which is the bag's start (``simulate``, ``import-if``).

Determinism: burst k is processed once tracks of a later burst and a receiver state at or after
burst k's last sample have arrived (or at ``finish()``), in burst order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spin_att_nodes.attitude.diff_phase import line_of_sight_eci, single_difference
from spin_att_nodes.constants import LAMBDA_L1_M
from spin_att_nodes.gnss.ephemeris import EphemerisSet
from spin_att_nodes.gnss.receiver_path import ReceiverPath
from spin_att_nodes.io.convert import ReceiverState, ephemeris_from_msg, ns_to_gps_s, receiver_state_from_msg
from spin_att_nodes.io.typestore import header, msg_type, stamp_ns
from spin_att_nodes.pipeline.stage import Output

SAT_TRACK = "spin_att_msgs/msg/SatTrack"
GPS_EPHEMERIS = "spin_att_msgs/msg/GpsEphemeris"
RECEIVER_STATE = "spin_att_msgs/msg/ReceiverState"
DIFF_PHASE = "spin_att_msgs/msg/DiffPhase"
STATUS_TRACKED = 0


@dataclass(frozen=True)
class DiffPhaseConfig:
    """Parameters of the ``diff_phase`` node (SI units in the names)."""

    antenna_a: str = field(default="A", metadata={"description": "antenna id of A (baseline b_AB = r_A - r_B)"})
    antenna_b: str = field(default="B", metadata={"description": "antenna id of B"})
    baseline_body_m: tuple[float, ...] = field(
        default=(0.3, 0.0, 0.0), metadata={"description": "baseline r_A - r_B in the body frame, m (known geometry)"}
    )
    eci_epoch_gps_s: float = field(
        default=-1.0, metadata={"description": "GPS time at which eci = ECEF, s; < 0: the first burst's stamp"}
    )

    def __post_init__(self) -> None:
        if not self.antenna_a or not self.antenna_b or self.antenna_a == self.antenna_b:
            raise ValueError(f"antenna_b: must be a non-empty id different from antenna_a, got {self.antenna_b!r}")
        b = np.asarray(self.baseline_body_m, dtype=float)
        if b.shape != (3,) or not np.all(np.isfinite(b)) or not np.linalg.norm(b) > 0.0:
            raise ValueError(f"baseline_body_m: must be a finite non-zero 3-vector, got {self.baseline_body_m!r}")
        if not math.isfinite(self.eci_epoch_gps_s):
            raise ValueError(f"eci_epoch_gps_s: must be finite, got {self.eci_epoch_gps_s!r}")


class DiffPhaseStage:
    """Stage ``diff_phase`` (see the module docstring)."""

    name = "diff_phase"
    input_topics = {"/gnss/tracks": SAT_TRACK, "/gps/ephemeris": GPS_EPHEMERIS, "/nav/receiver_state": RECEIVER_STATE}
    output_topics = {"/gnss/diff_phase": DIFF_PHASE}

    def __init__(self, config: DiffPhaseConfig | None = None) -> None:
        self.config = config or DiffPhaseConfig()
        self._ephemerides = EphemerisSet()
        self._states: list[ReceiverState] = []
        self._path: ReceiverPath | None = None  # through self._states, made when first needed after a change
        self._bursts: dict[int, list[Any]] = {}
        self._t_end: dict[int, float] = {}  # burst -> its last sample time, GPS s (kept as tracks arrive)
        self._eci_epoch_gps_s = self.config.eci_epoch_gps_s if self.config.eci_epoch_gps_s >= 0.0 else None
        self.causes: list[str] = []
        """Warning lines for the runner (``pipeline/causes.py``)."""

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """Buffer the input; process every burst that became complete."""
        if topic == "/gps/ephemeris":
            self._ephemerides.add(ephemeris_from_msg(msg))
        elif topic == "/nav/receiver_state":
            state = receiver_state_from_msg(msg)
            if np.all(np.isfinite(state.position_ecef_m)) and np.all(np.isfinite(state.velocity_ecef_m_s)):
                self._states.append(state)
                self._path = None
            else:
                self.causes.append("diff_phase: /nav/receiver_state: non-finite position or velocity: state ignored")
        elif topic == "/gnss/tracks":
            if self._eci_epoch_gps_s is None:
                self._eci_epoch_gps_s = ns_to_gps_s(stamp_ns(msg))
            k = int(msg.burst_index)
            self._bursts.setdefault(k, []).append(msg)
            t_end = ns_to_gps_s(stamp_ns(msg)) + (float(msg.t_rel_s[-1]) if len(msg.t_rel_s) else 0.0)
            self._t_end[k] = max(self._t_end.get(k, -math.inf), t_end)
        return self._ready(final=False)

    def finish(self) -> list[Output]:
        """Process every buffered burst."""
        return self._ready(final=True)

    def _ready(self, final: bool) -> list[Output]:
        out: list[Output] = []
        latest = max(self._bursts, default=-1)
        t_state = self._states[-1].t_gps_s if self._states else -math.inf
        for k in sorted(self._bursts):
            if not final and (k == latest or t_state < self._t_end[k]):
                break
            del self._t_end[k]
            out.extend(self._process(k, self._bursts.pop(k)))
        return out

    def _process(self, burst_index: int, tracks: list[Any]) -> list[Output]:
        cfg = self.config
        by_prn: dict[int, dict[str, Any]] = {}
        for m in tracks:
            if int(m.status) == STATUS_TRACKED and len(m.t_rel_s) > 0:
                by_prn.setdefault(int(m.prn), {})[str(m.antenna_id)] = m
        pairs = [(prn, by_prn[prn][cfg.antenna_a], by_prn[prn][cfg.antenna_b]) for prn in sorted(by_prn)
                 if cfg.antenna_a in by_prn[prn] and cfg.antenna_b in by_prn[prn]]
        sds = [single_difference(
            ta.t_rel_s, ta.carrier_phase_cycles, ta.carrier_phase_sigma_cycles, ta.data_bits,
            tb.t_rel_s, tb.carrier_phase_cycles, tb.carrier_phase_sigma_cycles, tb.data_bits,
            LAMBDA_L1_M, tb.doppler_hz,
        ) for _, ta, tb in pairs]
        reasons, solve = [], []
        for i, ((prn, ta, tb), sd) in enumerate(zip(pairs, sds, strict=True)):
            reasons.append("")
            if stamp_ns(tb) != stamp_ns(ta):
                reasons[i] = "tracks of A and B have different stamps"
            elif sd.t_rel_s.size == 0:
                reasons[i] = "no sample times common to A and B"
            elif not self._states:
                reasons[i] = "no receiver state"
            else:
                t_mid = ns_to_gps_s(stamp_ns(ta)) + 0.5 * (sd.t_rel_s[0] + sd.t_rel_s[-1])
                eph = self._ephemerides.select(prn, t_mid)
                if eph is None:
                    reasons[i] = f"no ephemeris for PRN {prn}"
                else:
                    solve.append((i, eph, t_mid))
        los = np.full((len(pairs), 3), np.nan)
        if solve:  # every line of sight of the burst in one light-time solution
            idx, ephs, t_mid = zip(*solve, strict=True)
            if self._path is None:
                self._path = ReceiverPath.from_states(self._states)
            rx = self._path.position_ecef_m_at(np.array(t_mid))
            los[list(idx)] = line_of_sight_eci(ephs, rx, t_mid, self._epoch(stamp_ns(pairs[0][1])))
        return [self._message(burst_index, prn, ta, sd, los[i], reasons[i])
                for i, ((prn, ta, _), sd) in enumerate(zip(pairs, sds, strict=True))]

    def _epoch(self, t_ns: int) -> float:
        return float(self._eci_epoch_gps_s if self._eci_epoch_gps_s is not None else ns_to_gps_s(t_ns))

    def _message(self, burst_index: int, prn: int, ta: Any, sd: Any, los: np.ndarray, reason: str) -> Output:
        t_ns = stamp_ns(ta)
        if not reason and not np.all(np.isfinite(los)):
            reason, los = f"line of sight to PRN {prn} not finite (ephemeris or receiver state)", np.full(3, np.nan)
        if not reason and not (np.all(np.isfinite(sd.single_diff_range_m)) and np.all(np.isfinite(sd.sigma_m))):
            reason = "single difference not finite (track values)"
        if reason:
            self.causes.append(f"diff_phase: burst {burst_index} PRN {prn}: {reason}")
        msg = msg_type(DIFF_PHASE)(
            header=header(t_ns, "eci"),
            burst_index=burst_index,
            prn=prn,
            antenna_a=self.config.antenna_a,
            antenna_b=self.config.antenna_b,
            baseline_body_m=np.asarray(self.config.baseline_body_m, dtype=float),
            arc_id=burst_index,
            eci_epoch_gps_s=self._epoch(t_ns),
            wavelength_m=LAMBDA_L1_M,
            t_rel_s=sd.t_rel_s,
            single_diff_range_m=sd.single_diff_range_m,
            sigma_m=sd.sigma_m,
            los_eci=los,
            half_cycle_corrected=sd.half_cycle_corrected,
            status_reason=reason,
        )
        return Output.stamped("/gnss/diff_phase", DIFF_PHASE, msg)
