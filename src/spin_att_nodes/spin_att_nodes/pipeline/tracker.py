"""The tracker stage: RF bursts -> per (antenna, PRN) smoothed tracks (issue 4, paper Section II).

| topic | type | direction | meaning |
|---|---|---|---|
| ``/rf/bursts`` | spin_att_msgs/RfBurst | in | raw samples of every antenna, one burst |
| ``/gps/ephemeris`` | spin_att_msgs/GpsEphemeris | in | broadcast ephemerides (aiding) |
| ``/nav/receiver_state`` | spin_att_msgs/ReceiverState | in | secondary receiver position/velocity (aiding) |
| ``/gnss/tracks`` | spin_att_msgs/SatTrack | out | one per burst, antenna and PRN considered |

Per burst and antenna: PRNs considered = those with an ephemeris more than ``elevation_mask_deg``
above the Earth's limb seen from the receiver (aided: from a rocket at altitude ``h`` the limb lies
``acos(R / (R + h))`` below the local horizon, 17 deg at 300 km, and the antennas see satellites
down to it) or all 32 (unaided: no ephemeris, no receiver state, or ``aiding`` off).
A PRN tracked in the previous burst starts from that burst's smoothed end state, propagated over
the gap (code phase) and the aided Doppler prediction; other PRNs get an FFT acquisition whose
Doppler window is the aided prediction +- 3 sigma (unaided: +- ``unaided_doppler_halfwidth_hz``).
Tracks with estimated C/N0 below ``detection_cn0_dbhz`` are reported ``STATUS_WEAK``; PRNs not
found ``STATUS_NOT_DETECTED``; unusable bursts/antennas ``STATUS_BAD_INPUT``, each with a reason.

A signal lost (not tracked in a burst) coasts on its last tracked state: for
``PREDICT_MAX_GAP_S`` (5 s) after that state it is predicted in every burst, as a tracked one is
(aided Doppler, code propagated over the gap), and tracked again from the prediction as soon as
it is back; a fade at the body-blockage edge lasts a few bursts, and an FFT detection needs
several dB more C/N0 than tracking from a prediction. A PRN neither tracked nor coasting is
searched again every ``reacquisition_interval_s`` (a coasting one's failed prediction too). A
burst stamped outside the ephemerides received, or more than ``receiver_state_max_gap_s``
outside two or more receiver states, is ``STATUS_BAD_INPUT`` (aided: its time tag disagrees with
the navigation streams). While the front-end
clock drift is unknown (first burst), the highest PRNs are searched over its whole a-priori range
first and the median Doppler residual narrows every other search.

Output (SatTrack, per the .msg): ``t_rel_s`` = the accumulation interval starts (C/A code epochs)
plus the end of the last interval; carrier phase continuous within the burst (data bits in
``data_bits``, relative to +1 in the first interval, so the phase is defined up to a multiple of
half a cycle); ``amplitude`` in units where the noise of a 1 ms accumulation has unit variance per
component (``amplitude^2 / (2 T) = C/N0``); ``cn0_dbhz`` estimated (after quantisation loss).

Aiding model: predicted Doppler = ``-range_rate / lambda + f_L1 sv_clock_drift + clock_hz``,
with ``clock_hz = -f_L1 x (front-end clock drift)`` estimated from the median Doppler residual of
the tracked signals (both antennas share the clock) and carried across bursts as a random walk
(``clock_freq_psd_hz2_s``). Bit edges come from the predicted SV transmit time at the burst stamp.

Determinism: a burst is processed once a receiver state at or after its end has arrived (or at
``finish()``), in burst order, with the ephemerides received so far; so the output depends only on
per-topic order, not on interleaving. The independent per-signal work of a burst (each antenna's
noise estimate, each antenna's or PRN's acquisition search, the banks and lockstep filters of
contiguous parts of the tracks) runs on ``worker_threads`` threads (:mod:`gnss.workers`), its
results put back in order: the output is the one-thread output bit for bit, for any count.
"""
from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import C_M_S, CA_CHIP_RATE_HZ, CA_CODE_LENGTH, CODE_CARRIER_RATIO, F_L1_HZ, LAMBDA_L1_M
from spin_att_nodes.earth.horizon import geocentric_radius_m
from spin_att_nodes.gnss.acquisition import AcquisitionResult, acquire, detection_threshold
from spin_att_nodes.gnss.correlators import baseband, code_noise_variance
from spin_att_nodes.gnss.ephemeris import EphemerisError, EphemerisSet, LightTime, light_time_solution, satellite_state
from spin_att_nodes.gnss.frames import ecef_to_geodetic, eci_to_ecef, enu_rotation
from spin_att_nodes.gnss.receiver_path import ReceiverPath
from spin_att_nodes.gnss.tracking import TrackingParams, TrackRequest, TrackResult, track_burst
from spin_att_nodes.gnss.workers import resolve_threads, thread_map
from spin_att_nodes.io.convert import ReceiverState, ephemeris_from_msg, ns_to_gps_s, receiver_state_from_msg
from spin_att_nodes.io.typestore import header, msg_type, stamp_ns
from spin_att_nodes.pipeline.stage import Output
from spin_att_nodes.pipeline.warm_up import WarmUp

RF_BURST = "spin_att_msgs/msg/RfBurst"
GPS_EPHEMERIS = "spin_att_msgs/msg/GpsEphemeris"
RECEIVER_STATE = "spin_att_msgs/msg/ReceiverState"
SAT_TRACK = "spin_att_msgs/msg/SatTrack"
STATUS_TRACKED, STATUS_WEAK, STATUS_NOT_DETECTED, STATUS_BAD_INPUT, STATUS_FAILED = range(5)
ENCODING_REAL, ENCODING_COMPLEX = 0, 1
ALL_PRNS = list(range(1, 33))
COARSE_CLOCK_PRNS = 4
"""PRNs (highest first) searched over the whole clock uncertainty before the others."""
LOW_MARGIN_DEG = 5.0
LOW_RECHECK_S = 20.0
"""A PRN more than LOW_MARGIN_DEG below the elevation mask is not predicted for LOW_RECHECK_S
(a line of sight turns by < 3 deg in 20 s even from a rocket), which saves most light-time work."""
PREDICT_MAX_GAP_S = 5.0
"""A signal is predicted from its last tracked state for this long after it (code drift < 0.02 chip
aided); a lost signal coasts on that state meanwhile instead of waiting for an FFT detection."""


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of the ``tracker`` node (SI units in the names)."""

    accumulation_interval_s: float = field(default=1e-3, metadata={"description": "coherent accumulation interval, s (a multiple of 1 ms)"})
    bank_subblocks: int = field(default=4, metadata={"description": "sub-blocks per interval (Doppler dimension of the bank)"})
    bank_code_offsets: int = field(default=4, metadata={"description": "code offsets in the correlator bank (even: none at the predicted peak)"})
    bank_code_spacing_chips: float = field(default=0.36, metadata={"description": "code offset spacing of the bank, chips"})
    lma_iterations: int = field(
        default=1,
        metadata={
            "description": (
                "discriminator iterations per interval (1 = one Gauss-Newton step from the prediction)"
            )
        },
    )
    tracking_passes: int = field(
        default=2,
        metadata={
            "description": (
                "filter/smoother passes for a newly acquired signal, each re-linearising the discriminator at the "
                "smoothed states"
            )
        },
    )
    predicted_tracking_passes: int = field(
        default=1,
        metadata={
            "description": (
                "the same for a signal predicted from the previous burst (its bank centre is already close)"
            )
        },
    )
    acquisition_doppler_step_hz: float = field(default=250.0, metadata={"description": "FFT acquisition Doppler bin, Hz (divides 1 kHz)"})
    acquisition_max_ms: int = field(default=20, metadata={"description": "FFT acquisition: 1 ms blocks summed non-coherently"})
    acquisition_false_alarm_probability: float = field(
        default=1e-3,
        metadata={"description": "FFT acquisition: probability that noise alone passes, per PRN search"},
    )
    reacquisition_interval_s: float = field(
        default=2.0,
        metadata={"description": "a PRN not tracked is searched again after this long, s (0 = every burst)"},
    )
    unaided_doppler_halfwidth_hz: float = field(default=10000.0, metadata={"description": "unaided Doppler search half-width, Hz"})
    detection_cn0_dbhz: float = field(default=30.0, metadata={"description": "estimated C/N0 below which a track is WEAK, dB-Hz"})
    min_valid_fraction: float = field(default=0.5, metadata={"description": "intervals whose discriminator converged, below = FAILED"})
    clock_phase_psd_cycles2_s: float = field(
        default=2.5e-4,
        metadata={
            "description": (
                "clock white-frequency noise, carrier cycles^2/s (h0/2 f_L1^2; default: the scenario's OCXO, h0 = 2e-22)"
            )
        },
    )
    clock_freq_psd_hz2_s: float = field(
        default=1.0e-3,
        metadata={"description": "clock random-walk frequency noise, Hz^2/s (2 pi^2 h-2 f_L1^2; default: h-2 = 2e-23)"},
    )
    jerk_psd_hz2_s3: float = field(default=30.0, metadata={"description": "Doppler-rate random walk (line-of-sight jerk), Hz^2/s^3"})
    code_psd_chips2_s: float = field(default=1e-6, metadata={"description": "code-minus-carrier random walk, chips^2/s"})
    amplitude_psd_1_s: float = field(default=10.0, metadata={"description": "amplitude random walk, (normalised amplitude)^2/s"})
    bit_residual_threshold: float = field(default=1.0, metadata={"description": "data-bit test: residual-norm difference to flip, Eq. (7)"})
    aiding: bool = field(default=True, metadata={"description": "use ephemeris + receiver state to aid acquisition and bit edges"})
    elevation_mask_deg: float = field(
        default=0.0, metadata={"description": "aided PRN selection: elevation above the Earth's limb seen from the receiver, deg"}
    )
    clock_drift_sigma_s_s: float = field(default=1e-6, metadata={"description": "a-priori front-end clock drift 1-sigma, s/s"})
    aided_doppler_sigma_hz: float = field(
        default=3.0,
        metadata={"description": "geometric Doppler prediction 1-sigma (antenna motion, velocity error), Hz"},
    )
    doppler_rate_sigma_hz_s: float = field(default=5.0, metadata={"description": "Doppler-rate prior 1-sigma about the aided prediction, Hz/s"})
    unaided_doppler_rate_sigma_hz_s: float = field(default=20.0, metadata={"description": "Doppler-rate prior 1-sigma without aiding, Hz/s"})
    acquisition_doppler_sigma_hz: float = field(default=60.0, metadata={"description": "Doppler prior 1-sigma after FFT acquisition, Hz"})
    acquisition_code_sigma_chips: float = field(default=0.25, metadata={"description": "code-phase prior 1-sigma after FFT acquisition, chips"})
    saturation_fraction: float = field(default=0.9, metadata={"description": "an antenna with more samples than this at full scale is BAD_INPUT"})
    worker_threads: int = field(
        default=0,
        metadata={
            "description": (
                "threads for the independent per-signal work (correlator banks and filters, acquisition searches, "
                "noise estimates); 0 = $SPIN_ATT_WORKER_THREADS if set, else 1 (gnss.workers.MAX_DEFAULT_THREADS, "
                "measured); any count gives the same "
                "output bit for bit"
            )
        },
    )
    receiver_state_max_gap_s: float = field(
        default=10.0,
        metadata={
            "description": (
                "aided: a burst stamped farther than this before the first or after the last of two or more receiver "
                "states is BAD_INPUT (its time tag disagrees with the navigation stream), s"
            )
        },
    )

    def __post_init__(self) -> None:
        ms = self.accumulation_interval_s / 1e-3
        checks = [
            ("accumulation_interval_s", ms >= 1.0 - 1e-9 and abs(ms - round(ms)) < 1e-6, "a positive multiple of 1 ms"),
            ("bank_subblocks", 1 <= self.bank_subblocks <= 32, "in 1..32"),
            ("bank_code_offsets", 3 <= self.bank_code_offsets <= 15, "in 3..15"),
            ("bank_code_spacing_chips", 0.05 <= self.bank_code_spacing_chips <= 1.0, "in [0.05, 1]"),
            ("lma_iterations", 1 <= self.lma_iterations <= 50, "in 1..50"),
            ("tracking_passes", 1 <= self.tracking_passes <= 10, "in 1..10"),
            ("predicted_tracking_passes", 1 <= self.predicted_tracking_passes <= 10, "in 1..10"),
            ("acquisition_doppler_step_hz", self.acquisition_doppler_step_hz > 0
             and abs(1000.0 / self.acquisition_doppler_step_hz - round(1000.0 / self.acquisition_doppler_step_hz)) < 1e-9,
             "a divisor of 1000 Hz"),
            ("acquisition_max_ms", 1 <= self.acquisition_max_ms <= 1000, "in 1..1000"),
            ("acquisition_false_alarm_probability", 0.0 < self.acquisition_false_alarm_probability < 0.5, "in (0, 0.5)"),
            ("unaided_doppler_halfwidth_hz", 0 < self.unaided_doppler_halfwidth_hz <= 50000, "in (0, 50000]"),
            ("reacquisition_interval_s", 0.0 <= self.reacquisition_interval_s <= 3600.0, "in [0, 3600]"),
            ("min_valid_fraction", 0.0 <= self.min_valid_fraction <= 1.0, "in [0, 1]"),
            ("saturation_fraction", 0.0 < self.saturation_fraction <= 1.0, "in (0, 1]"),
            ("worker_threads", 0 <= self.worker_threads <= 64, "in 0..64 (0 = the default, gnss.workers)"),
        ]
        for name in ("clock_phase_psd_cycles2_s", "clock_freq_psd_hz2_s", "jerk_psd_hz2_s3", "code_psd_chips2_s",
                     "amplitude_psd_1_s", "clock_drift_sigma_s_s", "aided_doppler_sigma_hz", "doppler_rate_sigma_hz_s",
                     "unaided_doppler_rate_sigma_hz_s", "acquisition_doppler_sigma_hz", "acquisition_code_sigma_chips",
                     "bit_residual_threshold", "receiver_state_max_gap_s"):
            checks.append((name, np.isfinite(getattr(self, name)) and getattr(self, name) > 0, "finite and > 0"))
        for name, ok, what in checks:
            if not ok:
                raise ValueError(f"{name}: must be {what}, got {getattr(self, name)!r}")

    def tracking_params(self) -> TrackingParams:
        """The numerical settings handed to :func:`gnss.tracking.track_burst`."""
        return TrackingParams(
            accumulation_s=self.accumulation_interval_s,
            subblocks=self.bank_subblocks,
            code_offsets=self.bank_code_offsets,
            code_spacing_chips=self.bank_code_spacing_chips,
            lma_iterations=self.lma_iterations,
            passes=self.tracking_passes,
            clock_phase_psd_cycles2_s=self.clock_phase_psd_cycles2_s,
            clock_freq_psd_hz2_s=self.clock_freq_psd_hz2_s,
            jerk_psd_hz2_s3=self.jerk_psd_hz2_s3,
            code_psd_chips2_s=self.code_psd_chips2_s,
            amplitude_psd_1_s=self.amplitude_psd_1_s,
            bit_residual_threshold=self.bit_residual_threshold,
        )


class BadBurst(ValueError):
    """A burst or one antenna of it cannot be used; the message is the status reason."""


@dataclass
class _Aid:
    """Aided prediction of one PRN at one antenna's burst."""

    doppler_hz: float
    doppler_rate_hz_s: float
    sv_time_s: float
    geometric_doppler_hz: float
    elevation_deg: float


@dataclass
class _Last:
    """Smoothed end state of the previous burst's track of one (antenna, PRN)."""

    stamp_ns: int
    """Header stamp of that burst (int ns: float GPS seconds cannot hold code-phase precision)."""
    t_rel_s: float
    """Time of the end state after that stamp, s."""
    doppler_hz: float
    doppler_rate_hz_s: float
    code_phase_chips: float
    doppler_sigma_hz: float
    doppler_rate_sigma_hz_s: float
    code_sigma_chips: float
    coasting: bool = False
    """The signal was lost since (a later burst's prediction from this state failed)."""


def _decode_samples(msg: Any) -> NDArray[Any]:
    """(n_antennas, n) real float32 or complex64 samples, with checks (raises BadBurst)."""
    enc = int(msg.encoding)
    if enc not in (ENCODING_REAL, ENCODING_COMPLEX):
        raise BadBurst(f"unknown encoding {enc}")
    fs = float(msg.sample_rate_hz)
    if not (np.isfinite(fs) and fs > 0 and np.isfinite(float(msg.if_frequency_hz))):
        raise BadBurst(f"bad sample rate {fs} or IF {float(msg.if_frequency_hz)}")
    per = 2 if enc == ENCODING_COMPLEX else 1
    n_ant = len(msg.antenna_ids)
    n = int(msg.samples_per_antenna)
    data = np.asarray(msg.samples, dtype=np.int8)
    if n_ant == 0 or data.size != n_ant * n * per:
        raise BadBurst(f"burst holds {data.size} values, declared {n_ant} antennas x {n} samples x {per}")
    data = data.reshape(n_ant, n, per).astype(np.float32)
    return data[..., 0] + 1j * data[..., 1] if per == 2 else data[..., 0]


def _check_antenna(samples: NDArray[Any], bits: int, saturation_fraction: float) -> None:
    """Raise BadBurst when one antenna's samples are unusable (saturated, dead, out of range)."""
    comps = np.stack([samples.real, samples.imag]) if np.iscomplexobj(samples) else samples[None]
    full = float(2 ** max(int(bits), 1) - 1) if 1 <= int(bits) <= 7 else 127.0
    mag = np.abs(comps)
    peak = float(mag.max())
    if peak > full:
        raise BadBurst(f"samples exceed the {int(bits)}-bit range (|value| up to {int(peak)})")
    saturated = np.count_nonzero(mag >= full) / mag.size
    if saturated > saturation_fraction and full > 1:
        raise BadBurst(f"saturated: {100 * saturated:.0f}% of samples at full scale")
    if comps.min() == comps.max():
        raise BadBurst("no signal: all samples equal")


_LOADING = threading.Lock()


def warm_up() -> None:
    """Load what tracking the first burst needs, by tracking a synthetic 4 ms burst of noise
    (the output is discarded): the compiled kernels (built ahead of time, :mod:`spin_att_nodes.aot`:
    ~1 ms; else from numba's cache: numba's import and first dispatch, ~0.5 CPU s, more than a
    whole burst's tracking), scipy.linalg, numpy.fft and scipy.special. The real functions on real-typed arrays: the same kernel signatures as
    the bursts' (none is compiled anew). Only caches of pure functions are filled; once per
    process: a call while another thread loads waits for it, a later one returns at once (one
    after a failure tries again).
    """
    with _LOADING:
        _load()


@cache
def _load() -> None:
    fs = 4.092e6
    samples = np.random.default_rng(0).integers(-3, 4, size=round(4e-3 * fs)).astype(np.float32)
    z = baseband(samples, fs, 1.0e6)
    noise_var = code_noise_variance(z, fs)
    acquire(z, fs, [1], np.zeros(1), np.full(1, 500.0), 2)
    detection_threshold(1e-3, 2, 100)
    request = TrackRequest(antenna=0, prn=1, doppler_hz=0.0, code_phase_chips=0.0, doppler_sigma_hz=10.0,
                           code_sigma_chips=0.1, doppler_rate_hz_s=0.0, doppler_rate_sigma_hz_s=5.0, sv_time_s=np.nan)
    track_burst([z], [noise_var], fs, F_L1_HZ, [request], TrackingParams())


class TrackerStage:
    """Stage ``tracker``: see the module docstring."""

    name = "tracker"
    input_topics = {"/rf/bursts": RF_BURST, "/gps/ephemeris": GPS_EPHEMERIS, "/nav/receiver_state": RECEIVER_STATE}
    output_topics = {"/gnss/tracks": SAT_TRACK}

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._params = self.config.tracking_params()
        self._predicted_params = dataclasses.replace(self._params, passes=self.config.predicted_tracking_passes)
        self._threads = resolve_threads(self.config.worker_threads)
        self._eph = EphemerisSet()
        self._states: list[ReceiverState] = []
        self._path: ReceiverPath | None = None  # through self._states, made when first needed after a change
        self._pending: list[tuple[Any, int]] = []
        self._antennas: list[str] = []
        self._last: dict[tuple[str, int], _Last] = {}
        self._clock_hz = 0.0
        self._clock_var_hz2 = (self.config.clock_drift_sigma_s_s * F_L1_HZ) ** 2
        self._clock_t_gps_s: float | None = None
        self._tau: dict[int, tuple[Any, NDArray[np.float64]]] = {}
        self._searched_ns: dict[tuple[str, int], int] = {}
        self._low: dict[int, float] = {}
        self._burst_stamps: set[int] = set()
        self._tracked_ns = -1
        """Stamp of the latest burst handed to tracking (int ns)."""
        self.causes: list[str] = []
        """Warning lines for the runner (``pipeline/causes.py``): duplicates, unusable bursts."""
        self._warm_up: WarmUp | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_warm_up"] = None  # a thread does not travel (a spawned worker starts its own)
        return state

    @staticmethod
    def preload() -> None:
        """The one-off loading (:func:`warm_up`) before any tracker exists: run by a worker process
        started ahead of its stages (``pipeline.pipelined.Pipelined.ahead``) while its parent
        starts up; :meth:`start` then finds it done."""
        warm_up()

    def start(self) -> None:
        """Start :func:`warm_up` on a thread (once; also done by the first message): a runner that
        calls this ahead of the stream overlaps the one-off loading with its own start-up. The
        first burst (or ``finish``) waits for it, so it never outlives the stream; a failure is one
        line in :attr:`causes` (the bursts then load what they need themselves). Not at
        construction: ``pipeline.pipelined`` forks its worker only when no other thread runs."""
        if self._warm_up is None:
            self._warm_up = WarmUp(warm_up, "tracker-warm-up")

    def _join_warm_up(self) -> None:
        error = self._warm_up.join() if self._warm_up is not None else None  # at once after the first burst
        if error is not None:
            self.causes.append(f"tracker: kernel warm-up failed ({type(error).__name__}: {error}); "
                               "the bursts load what they need")

    # -- stream handling ------------------------------------------------------------------------

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """Buffer the input; process every burst whose receiver state has arrived."""
        self.start()
        if topic == "/gps/ephemeris":
            try:
                self._eph.add(ephemeris_from_msg(msg))
            except (EphemerisError, ValueError):
                return []
            return []
        if topic == "/nav/receiver_state":
            state = receiver_state_from_msg(msg)
            if all(np.isfinite(state.position_ecef_m)) and all(np.isfinite(state.velocity_ecef_m_s)):
                self._states.append(state)
                self._states.sort(key=lambda s: s.t_gps_s)
                self._path = None
            return self._drain(final=False)
        if topic == "/rf/bursts":
            self._add_burst(msg, log_time_ns)
            return self._drain(final=False)
        return []

    def _add_burst(self, msg: Any, log_time_ns: int) -> None:
        """Queue a burst in stamp order; a duplicate, or one older than a burst already tracked, is dropped."""
        t_ns = stamp_ns(msg)
        if t_ns in self._burst_stamps:
            self.causes.append(f"tracker: /rf/bursts: duplicate burst {int(msg.burst_index)} "
                               f"(stamp {t_ns} ns seen before) dropped")
            return
        self._burst_stamps.add(t_ns)
        if t_ns <= self._tracked_ns:
            self.causes.append(f"tracker: /rf/bursts: burst {int(msg.burst_index)} out of order "
                               f"(stamp {t_ns} ns before a burst already tracked) dropped")
            return
        later = [i for i, (m, _) in enumerate(self._pending) if stamp_ns(m) > t_ns]
        if later:
            self.causes.append(f"tracker: /rf/bursts: burst {int(msg.burst_index)} out of order "
                               f"(stamp {t_ns} ns after a later one); put back in stamp order")
        self._pending.insert(later[0] if later else len(self._pending), (msg, log_time_ns))

    def finish(self) -> list[Output]:
        """Process the bursts still waiting for a receiver state."""
        out = self._drain(final=True)
        self._join_warm_up()
        return out

    def _drain(self, final: bool) -> list[Output]:
        out: list[Output] = []
        while self._pending:
            msg, t_ns = self._pending[0]
            if not final and not self._ready(msg):
                break
            self._join_warm_up()
            self._pending.pop(0)
            self._tracked_ns = stamp_ns(msg)
            out.extend(Output("/gnss/tracks", SAT_TRACK, m, t_ns) for m in self.process_burst(msg))
        return out

    def _ready(self, msg: Any) -> bool:
        if not self.config.aiding:
            return True
        t0 = ns_to_gps_s(stamp_ns(msg))
        fs = float(msg.sample_rate_hz)
        t_end = t0 + (int(msg.samples_per_antenna) / fs if fs > 0 else 0.0)
        return bool(self._states) and self._states[-1].t_gps_s >= t_end

    # -- one burst ------------------------------------------------------------------------------

    def process_burst(self, msg: Any) -> list[Any]:
        """All SatTrack messages of one burst (every antenna and PRN considered)."""
        t0 = ns_to_gps_s(stamp_ns(msg))
        ids = [str(a) for a in msg.antenna_ids]
        for a in ids:
            if a not in self._antennas:
                self._antennas.append(a)
        far = self._outside_aiding(t0)
        if far:
            self.causes.append(f"tracker: burst {int(msg.burst_index)} unusable: {far}")
            return [self._status_msg(msg, a, p, STATUS_BAD_INPUT, far) for a in self._antennas for p in ALL_PRNS]
        aid = self._aiding(t0, float(msg.sample_rate_hz), int(msg.samples_per_antenna))
        prns = sorted(aid) if aid is not None else ALL_PRNS
        try:
            samples = _decode_samples(msg)
        except BadBurst as exc:
            self.causes.append(f"tracker: burst {int(msg.burst_index)} unusable: {exc}")
            return [self._status_msg(msg, a, p, STATUS_BAD_INPUT, str(exc)) for a in self._antennas for p in prns]
        out: list[Any] = []
        good: dict[str, int] = {}
        for a in self._antennas:
            if a not in ids:
                self.causes.append(f"tracker: burst {int(msg.burst_index)}: antenna {a} missing")
                out.extend(self._status_msg(msg, a, p, STATUS_BAD_INPUT, f"antenna {a} missing from burst") for p in prns)
                continue
            try:
                _check_antenna(samples[ids.index(a)], int(msg.bits_per_sample), self.config.saturation_fraction)
            except BadBurst as exc:
                self.causes.append(f"tracker: burst {int(msg.burst_index)} antenna {a} unusable: {exc}")
                out.extend(self._status_msg(msg, a, p, STATUS_BAD_INPUT, str(exc)) for p in prns)
                continue
            good[a] = ids.index(a)
        if good:
            try:
                out.extend(self._track(msg, t0, samples, good, prns, aid))
            except ValueError as exc:  # e.g. a burst too short for two intervals
                self.causes.append(f"tracker: burst {int(msg.burst_index)} not tracked: {exc}")
                out.extend(self._status_msg(msg, a, p, STATUS_BAD_INPUT, str(exc)) for a in good for p in prns)
        order = {a: i for i, a in enumerate(self._antennas)}
        out.sort(key=lambda m: (order[m.antenna_id], int(m.prn)))
        return out

    def _track(
        self, msg: Any, t0: float, samples: NDArray[Any], good: dict[str, int], prns: list[int], aid: dict[int, _Aid] | None
    ) -> list[Any]:
        """Track every considered PRN on the usable antennas: predicted ones first, then acquisition."""
        fs = float(msg.sample_rate_hz)
        names = list(good)
        def antenna_input(a: str) -> tuple[NDArray[np.complex64], float]:
            z = baseband(samples[good[a]], fs, float(msg.if_frequency_hz))
            return z, code_noise_variance(z, fs)

        zs, nvar = (list(v) for v in zip(*thread_map(antenna_input, names, self._threads), strict=True))
        predicted, to_acquire, reasons = self._plan(msg, t0, names, prns, aid)
        results: dict[tuple[int, int], TrackResult] = {}
        now_ns = stamp_ns(msg)
        for r in track_burst(zs, nvar, fs, F_L1_HZ, predicted, self._predicted_params, threads=self._threads):
            key = (r.request.antenna, r.request.prn)
            searched = self._searched_ns.get((names[key[0]], key[1]))
            if self._classify(r)[0] == STATUS_TRACKED:
                results[key] = r
            elif self._last[(names[key[0]], key[1])].coasting and searched is not None and (
                    0 <= (now_ns - searched) * 1e-9 < self.config.reacquisition_interval_s):
                results[key] = r  # still lost: reported as the coasting prediction found it
            else:
                to_acquire.append(key)
                self._searched_ns[(names[key[0]], key[1])] = now_ns
        n_ms = int(min(self.config.acquisition_max_ms, np.floor(int(msg.samples_per_antenna) / fs / 1e-3) - 1))
        if n_ms < 1:
            reasons.update(dict.fromkeys(to_acquire, (STATUS_BAD_INPUT, "burst shorter than 2 ms")))
            to_acquire = []
        requests = self._acquisition_requests(zs, fs, n_ms, t0, to_acquire, aid, reasons)
        for r in track_burst(zs, nvar, fs, F_L1_HZ, requests, self._params, threads=self._threads):
            results[(r.request.antenna, r.request.prn)] = r
        out = []
        for ai, a in enumerate(names):
            for p in prns:
                out.append(self._result_msg(msg, a, p, results.get((ai, p)), reasons.get((ai, p))))
        if aid is not None:
            self._update_clock(t0, [r for r in results.values() if self._classify(r)[0] == STATUS_TRACKED], aid)
        return out

    def _plan(
        self, msg: Any, t0: float, names: list[str], prns: list[int], aid: dict[int, _Aid] | None
    ) -> tuple[list[TrackRequest], list[tuple[int, int]], dict[tuple[int, int], tuple[int, str]]]:
        """Split the (antenna, PRN) pairs: predicted from the last burst, to acquire, or not searched now."""
        cfg = self.config
        predicted: list[TrackRequest] = []
        to_acquire: list[tuple[int, int]] = []
        reasons: dict[tuple[int, int], tuple[int, str]] = {}
        now_ns = stamp_ns(msg)
        for ai, a in enumerate(names):
            for p in prns:
                last = self._last.get((a, p))
                searched = self._searched_ns.get((a, p))
                if last is not None and not 0.0 < self._gap_s(msg, last) < PREDICT_MAX_GAP_S:
                    del self._last[(a, p)]
                    last = None
                if last is not None:
                    predicted.append(self._predict(ai, p, self._gap_s(msg, last), t0, last, aid))
                elif searched is None or not 0 <= (now_ns - searched) * 1e-9 < cfg.reacquisition_interval_s:
                    to_acquire.append((ai, p))
                    self._searched_ns[(a, p)] = now_ns
                else:
                    reasons[(ai, p)] = (
                        STATUS_NOT_DETECTED,
                        f"not found {(now_ns - searched) * 1e-9:.1f} s ago; searched again every "
                        f"{cfg.reacquisition_interval_s} s",
                    )
        return predicted, to_acquire, reasons

    def _acquisition_requests(
        self, zs: list[NDArray[np.complex64]], fs: float, n_ms: int, t0: float, to_acquire: list[tuple[int, int]],
        aid: dict[int, _Aid] | None, reasons: dict[tuple[int, int], tuple[int, str]],
    ) -> list[TrackRequest]:
        """FFT acquisition of ``to_acquire``; the detections as track requests, the rest in ``reasons``."""
        cfg = self.config
        if not to_acquire:
            return []
        if aid is not None and np.sqrt(self._clock_var_at(t0)) > cfg.acquisition_doppler_sigma_hz:
            self._coarse_clock(zs[0], fs, n_ms, t0, aid, [p for (aj, p) in to_acquire if aj == 0])
        half_aided = 3.0 * np.hypot(np.sqrt(self._clock_var_at(t0)), cfg.aided_doppler_sigma_hz)
        searches = []
        for ai in range(len(zs)):
            want = [p for (aj, p) in to_acquire if aj == ai]
            if not want:
                continue
            if aid is not None:
                centers = np.array([aid[p].doppler_hz for p in want])
                half = np.full(len(want), half_aided + cfg.acquisition_doppler_step_hz)
            else:
                centers = np.zeros(len(want))
                half = np.full(len(want), cfg.unaided_doppler_halfwidth_hz)
            searches.append((ai, want, centers, half))
        # antennas searched on threads of their own when several are (alike: the same PRNs lost),
        # else the one antenna's PRNs on the threads
        per_search = 1 if len(searches) > 1 else self._threads

        def search(s: tuple[int, list[int], NDArray[np.float64], NDArray[np.float64]]) -> list[AcquisitionResult]:
            return acquire(zs[s[0]], fs, s[1], s[2], s[3], n_ms, cfg.acquisition_doppler_step_hz, threads=per_search)

        requests = []
        for (ai, *_), found in zip(searches, thread_map(search, searches, self._threads), strict=True):
            for acq in found:
                threshold = detection_threshold(cfg.acquisition_false_alarm_probability, acq.n_blocks, acq.n_cells)
                if acq.metric < threshold:
                    reasons[(ai, acq.prn)] = (
                        STATUS_NOT_DETECTED, f"acquisition peak {acq.metric:.2f} below threshold {threshold:.2f}"
                    )
                    continue
                a_p = aid.get(acq.prn) if aid is not None else None
                requests.append(
                    TrackRequest(
                        antenna=ai,
                        prn=acq.prn,
                        doppler_hz=acq.doppler_hz,
                        code_phase_chips=acq.code_phase_chips,
                        doppler_sigma_hz=cfg.acquisition_doppler_sigma_hz,
                        code_sigma_chips=cfg.acquisition_code_sigma_chips,
                        doppler_rate_hz_s=a_p.doppler_rate_hz_s if a_p else 0.0,
                        doppler_rate_sigma_hz_s=cfg.doppler_rate_sigma_hz_s if a_p else cfg.unaided_doppler_rate_sigma_hz_s,
                        sv_time_s=a_p.sv_time_s if a_p else np.nan,
                    )
                )
        return requests

    def _result_msg(
        self, msg: Any, antenna: str, prn: int, r: TrackResult | None, reason: tuple[int, str] | None
    ) -> Any:
        """The SatTrack of one (antenna, PRN); remembers a tracked end state for the next burst."""
        if r is None:
            self._coast(antenna, prn)
            status, text = reason or (STATUS_NOT_DETECTED, "not acquired")
            return self._status_msg(msg, antenna, prn, status, text)
        status, text = self._classify(r)
        if status == STATUS_TRACKED:
            self._last[(antenna, prn)] = _Last(
                stamp_ns=stamp_ns(msg),
                t_rel_s=float(r.t_rel_s[-1]),
                doppler_hz=float(r.state[-1, 1]),
                doppler_rate_hz_s=float(r.state[-1, 2]),
                code_phase_chips=float(r.state[-1, 3]),
                doppler_sigma_hz=float(r.sigma[-1, 1]),
                doppler_rate_sigma_hz_s=float(r.sigma[-1, 2]),
                code_sigma_chips=float(r.sigma[-1, 3]),
            )
        else:
            self._coast(antenna, prn)
        return self._track_msg(msg, antenna, r, status, text)

    def _coast(self, antenna: str, prn: int) -> None:
        """A signal not tracked in this burst keeps its last tracked state, marked lost, for the
        predictions of the next ``PREDICT_MAX_GAP_S`` (fades at the body-blockage edge last a few
        bursts; an FFT detection needs several dB more C/N0 than tracking from a prediction)."""
        last = self._last.get((antenna, prn))
        if last is not None:
            self._last[(antenna, prn)] = dataclasses.replace(last, coasting=True)

    def _classify(self, r: TrackResult) -> tuple[int, str]:
        if r.valid_fraction < self.config.min_valid_fraction:
            return STATUS_FAILED, f"discriminator converged in {100 * r.valid_fraction:.0f}% of intervals"
        if not r.cn0_dbhz >= self.config.detection_cn0_dbhz:
            return STATUS_WEAK, f"estimated C/N0 {r.cn0_dbhz:.1f} dB-Hz below {self.config.detection_cn0_dbhz} dB-Hz"
        return STATUS_TRACKED, ""

    @staticmethod
    def _gap_s(msg: Any, last: _Last) -> float:
        """Time from the previous track's end state to this burst's first sample, s."""
        return (stamp_ns(msg) - last.stamp_ns) * 1e-9 - last.t_rel_s

    def _predict(
        self, ai: int, prn: int, gap: float, t0: float, last: _Last, aid: dict[int, _Aid] | None
    ) -> TrackRequest:
        """Bank centre for a PRN tracked in the previous burst: code propagated over the gap."""
        cfg = self.config
        a_p = aid.get(prn) if aid is not None else None
        if a_p is not None:
            f_c = a_p.doppler_hz
            sig_f = float(np.hypot(cfg.aided_doppler_sigma_hz, np.sqrt(self._clock_var_at(t0))))
            rate, rate_sig = a_p.doppler_rate_hz_s, cfg.doppler_rate_sigma_hz_s
        else:
            # extrapolated with the smoothed end state; its uncertainty plus a Doppler-rate walk
            f_c = last.doppler_hz + last.doppler_rate_hz_s * gap
            rate_sig = float(np.hypot(last.doppler_rate_sigma_hz_s, cfg.unaided_doppler_rate_sigma_hz_s))
            sig_f = float(np.hypot(last.doppler_sigma_hz, rate_sig * gap))
            rate = last.doppler_rate_hz_s
        code = last.code_phase_chips + (CA_CHIP_RATE_HZ + CODE_CARRIER_RATIO * 0.5 * (last.doppler_hz + f_c)) * gap
        # the previous posterior, plus a trapezoid-rule Doppler error of sig_f over the gap
        code_sig = float(np.hypot(last.code_sigma_chips, CODE_CARRIER_RATIO * sig_f * gap))
        return TrackRequest(
            antenna=ai,
            prn=prn,
            doppler_hz=float(f_c),
            code_phase_chips=float(np.mod(code, CA_CODE_LENGTH)),
            doppler_sigma_hz=float(max(sig_f, 1.0)),
            code_sigma_chips=float(code_sig),
            doppler_rate_hz_s=float(rate),
            doppler_rate_sigma_hz_s=float(rate_sig),
            sv_time_s=a_p.sv_time_s if a_p is not None else np.nan,
        )

    # -- aiding ---------------------------------------------------------------------------------

    def _receiver_at(self, t_gps_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
        """Receiver position, velocity, acceleration at ``t_gps_s`` (:class:`ReceiverPath`)."""
        if not self._states:
            return None
        if self._path is None:
            self._path = ReceiverPath.from_states(self._states)
        return self._path.state_ecef(t_gps_s)

    def _outside_aiding(self, t0: float) -> str:
        """Why a burst at ``t0`` lies outside what aids it, or '' (aiding on).

        Outside the span of the broadcast ephemerides received, or farther than
        ``receiver_state_max_gap_s`` outside that of two or more receiver states, the burst's
        time tag disagrees with the navigation streams: extrapolated, the aiding would be wrong,
        and unaided the burst would cost a cold search of every PRN (~15 s). A set of ephemerides
        that does not cover the capture wants ``aiding: false``.
        """
        if not self.config.aiding:
            return ""
        if self._eph.prns():
            lo, hi = self._eph.span_gps_s()
            if not lo <= t0 <= hi:
                return (f"burst stamp outside the broadcast ephemerides received (their fit intervals cover "
                        f"{hi - lo:.0f} s, the stamp is {max(lo - t0, t0 - hi):.0f} s beyond): its time tag "
                        f"disagrees with the navigation stream")
        if len(self._states) < 2:
            return ""
        first, last = self._states[0].t_gps_s, self._states[-1].t_gps_s
        gap = max(first - t0, t0 - last)
        if gap <= self.config.receiver_state_max_gap_s:
            return ""
        side = "before the first" if t0 < first else "after the last"
        return (f"burst stamp {gap:.1f} s {side} receiver state (limit receiver_state_max_gap_s = "
                f"{self.config.receiver_state_max_gap_s} s): its time tag disagrees with the navigation stream")

    def _aiding(self, t0: float, fs: float, n: int) -> dict[int, _Aid] | None:
        """Aided Doppler, Doppler rate and SV time for every visible PRN, or None (unaided)."""
        if not self.config.aiding or len(self._eph) == 0:
            return None
        rx = self._receiver_at(t0)
        if rx is None:
            return None
        pos, vel, acc = rx
        dur = n / fs if fs > 0 and n > 0 else 0.0228
        lat, lon, _ = ecef_to_geodetic(pos)
        up = enu_rotation(lat, lon)[2]
        limb_depression_deg = float(np.degrees(np.arccos(min(1.0, float(geocentric_radius_m(pos)) / float(np.linalg.norm(pos))))))
        times = np.array([t0, t0 + dur])
        rx_pos = pos[None] + vel[None] * (times - t0)[:, None] + 0.5 * acc[None] * ((times - t0) ** 2)[:, None]
        rx_vel = vel[None] + acc[None] * (times - t0)[:, None]
        chosen = [(prn, self._eph.select(prn, t0)) for prn in self._eph.prns()]
        chosen = [(prn, eph) for prn, eph in chosen if eph is not None
                  and not (prn in self._low and 0.0 <= t0 - self._low[prn] < LOW_RECHECK_S)]
        if not chosen:
            return None
        lt = self._light_time(chosen, rx_pos, times)
        los = lt.sat_ecef_m - rx_pos
        u = los / np.linalg.norm(los, axis=-1, keepdims=True)
        elevation_deg = np.degrees(np.arcsin(u[:, 0] @ up))
        rate_m_s = np.sum((lt.sat_vel_ecef_m_s - rx_vel) * u, axis=-1)
        f_geo = -rate_m_s / LAMBDA_L1_M + F_L1_HZ * lt.sat_clock_drift_s_s
        out: dict[int, _Aid] = {}
        above_limb_deg = elevation_deg + limb_depression_deg
        for i, (prn, _) in enumerate(chosen):
            if above_limb_deg[i] < self.config.elevation_mask_deg - LOW_MARGIN_DEG:
                self._low[prn] = t0  # far below: skip it for a while
            if above_limb_deg[i] < self.config.elevation_mask_deg:
                continue
            out[prn] = _Aid(
                doppler_hz=float(f_geo[i, 0] + self._clock_hz),
                doppler_rate_hz_s=float((f_geo[i, 1] - f_geo[i, 0]) / dur),
                sv_time_s=float(np.mod(lt.t_tx_gps_s[i, 0] - np.floor(t0) + lt.sat_clock_s[i, 0], 1.0)),
                geometric_doppler_hz=float(f_geo[i, 0]),
                elevation_deg=float(elevation_deg[i]),
            )
        return out or None

    def _light_time(self, chosen: list[tuple[int, Any]], rx_pos: NDArray[np.float64], times: NDArray[np.float64]) -> LightTime:
        """:func:`light_time_solution` of every chosen (PRN, record), warm-started from the previous
        burst's light time; fields (S, N) in the order of ``chosen``, all satellites in two calls.

        The light time changes by < 2 us between bursts, which moves the satellite by < 1 cm, so
        one evaluation at the previous light time is as good as the full iteration.
        """
        warm = [i for i, (prn, eph) in enumerate(chosen) if prn in self._tau and self._tau[prn][0] is eph]
        cold = sorted(set(range(len(chosen))) - set(warm))
        parts: list[tuple[list[int], LightTime]] = []
        if cold:
            parts.append((cold, light_time_solution([chosen[i][1] for i in cold], rx_pos, times)))
        if warm:
            tau = np.array([self._tau[chosen[i][0]][1] for i in warm])
            pos, vel, clk, drift = satellite_state([chosen[i][1] for i in warm], times - tau)
            sat = eci_to_ecef(pos, tau, 0.0)
            rng = np.linalg.norm(sat - rx_pos, axis=-1)
            parts.append((warm, LightTime(sat, eci_to_ecef(vel, tau, 0.0), rng, times - tau, clk, drift)))
        order = np.argsort(np.concatenate([idx for idx, _ in parts]))
        lt = LightTime(*(np.concatenate(f)[order] for f in zip(*(part for _, part in parts), strict=True)))
        for i, (prn, eph) in enumerate(chosen):
            self._tau[prn] = (eph, lt.range_m[i] / C_M_S)
        return lt

    def _coarse_clock(self, z: NDArray[np.complex64], fs: float, n_ms: int, t0: float, aid: dict[int, _Aid],
                      prns: list[int]) -> None:
        """Unknown clock drift: wide search of the highest PRNs only, then narrow searches for all.

        The median of (acquired - geometric) Doppler over the detections gives the clock Doppler to
        about the acquisition accuracy; every aided prediction is moved by it.
        """
        cfg = self.config
        top = sorted(prns, key=lambda p: -aid[p].elevation_deg)[:COARSE_CLOCK_PRNS]
        half = 3.0 * float(np.sqrt(self._clock_var_at(t0))) + cfg.acquisition_doppler_step_hz
        found = [
            r.doppler_hz - aid[r.prn].geometric_doppler_hz
            for r in acquire(z, fs, top, np.array([aid[p].doppler_hz for p in top]), np.full(len(top), half), n_ms,
                             cfg.acquisition_doppler_step_hz, threads=self._threads)
            if r.metric >= detection_threshold(cfg.acquisition_false_alarm_probability, r.n_blocks, r.n_cells)
        ]
        if len(found) < 2:
            return
        self._clock_hz = float(np.median(found))
        self._clock_var_hz2 = cfg.acquisition_doppler_sigma_hz**2
        self._clock_t_gps_s = t0
        for a_p in aid.values():
            a_p.doppler_hz = a_p.geometric_doppler_hz + self._clock_hz

    def _clock_var_at(self, t0: float) -> float:
        if self._clock_t_gps_s is None:
            return self._clock_var_hz2
        return self._clock_var_hz2 + self.config.clock_freq_psd_hz2_s * max(t0 - self._clock_t_gps_s, 0.0)

    def _update_clock(self, t0: float, tracked: list[TrackResult], aid: dict[int, _Aid]) -> None:
        """Common-clock Doppler from the median residual of the tracked signals (scalar Kalman update)."""
        resid = []
        for r in tracked:
            a_p = aid.get(r.request.prn)
            if a_p is None:
                continue
            k = len(r.t_rel_s) // 2
            resid.append(float(r.state[k, 1]) - a_p.geometric_doppler_hz)
        prior_var = self._clock_var_at(t0)
        if len(resid) < 2:
            return
        meas = float(np.median(resid))
        meas_var = (1.2533 * self.config.aided_doppler_sigma_hz) ** 2 / len(resid)
        if abs(meas - self._clock_hz) > 5.0 * np.sqrt(prior_var + meas_var) and prior_var < 100.0:
            return
        gain = prior_var / (prior_var + meas_var)
        self._clock_hz += gain * (meas - self._clock_hz)
        self._clock_var_hz2 = (1.0 - gain) * prior_var
        self._clock_t_gps_s = t0

    # -- messages -------------------------------------------------------------------------------

    def _status_msg(self, burst: Any, antenna: str, prn: int, status: int, reason: str) -> Any:
        empty = np.zeros(0)
        return msg_type(SAT_TRACK)(
            header=header(stamp_ns(burst), antenna),
            burst_index=int(burst.burst_index),
            antenna_id=antenna,
            prn=int(prn),
            status=int(status),
            status_reason=reason,
            cn0_dbhz=float("nan"),
            t_rel_s=empty, carrier_phase_cycles=empty, carrier_phase_sigma_cycles=empty,
            doppler_hz=empty, doppler_sigma_hz=empty, doppler_rate_hz_s=empty, doppler_rate_sigma_hz_s=empty,
            code_phase_chips=empty, code_phase_sigma_chips=empty, amplitude=empty, amplitude_sigma=empty,
            data_bits=np.zeros(0, dtype=np.int8),
        )

    def _track_msg(self, burst: Any, antenna: str, r: TrackResult, status: int, reason: str) -> Any:
        x, s = r.state, r.sigma
        return msg_type(SAT_TRACK)(
            header=header(stamp_ns(burst), antenna),
            burst_index=int(burst.burst_index),
            antenna_id=antenna,
            prn=int(r.request.prn),
            status=int(status),
            status_reason=reason,
            cn0_dbhz=float(r.cn0_dbhz) if np.isfinite(r.cn0_dbhz) else float("nan"),
            t_rel_s=np.ascontiguousarray(r.t_rel_s),
            carrier_phase_cycles=np.ascontiguousarray(x[:, 0]),
            carrier_phase_sigma_cycles=np.ascontiguousarray(s[:, 0]),
            doppler_hz=np.ascontiguousarray(x[:, 1]),
            doppler_sigma_hz=np.ascontiguousarray(s[:, 1]),
            doppler_rate_hz_s=np.ascontiguousarray(x[:, 2]),
            doppler_rate_sigma_hz_s=np.ascontiguousarray(s[:, 2]),
            code_phase_chips=np.ascontiguousarray(x[:, 3]),
            code_phase_sigma_chips=np.ascontiguousarray(s[:, 3]),
            amplitude=np.ascontiguousarray(x[:, 4]),
            amplitude_sigma=np.ascontiguousarray(s[:, 4]),
            data_bits=np.ascontiguousarray(r.data_bits, dtype=np.int8),
        )
