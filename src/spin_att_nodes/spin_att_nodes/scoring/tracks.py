"""Score ``/gnss/tracks`` against the simulator's ``/truth/tracks`` (issue 4's "Done when" figures).

Tracks are matched by (burst_index, antenna_id, prn). Truth is interpolated linearly to the
tracker's times inside the truth's span (code: its deviation from the nominal chip ramp, unwrapped,
since the code phase itself advances ~1023 chips per truth step). Figures:

* ``detection_rate``: tracked fraction of the truth entries with C/N0 >= 35 dB-Hz;
* ``false_track_fraction``: tracked entries whose PRN is absent from the truth, blocked, or
  below 25 dB-Hz, over all tracked entries;
* phase: per track, the error minus one multiple of half a cycle (the median's nearest);
  ``slip_fraction`` = tracks whose error then still has points on different half-cycle levels
  (a wrong data-bit decision inside the burst); ``phase_nees_mean`` over the points of the
  tracks without a slip (``phase_nees_mean_all`` includes them);
  ``phase_mean_error_ratio_rms`` = RMS over tracks of the burst-mean phase error divided by
  ``sqrt(1 / (2 C/N0 T_burst))`` rad at the true C/N0 (target <= 1.5);
* ``doppler_nees_mean``, ``code_nees_mean``: normalised errors squared over all tracked points.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from spin_att_nodes.constants import CA_CHIP_RATE_HZ, CA_CODE_LENGTH
from spin_att_nodes.io.bag import BagReader

STATUS_TRACKED = 0
DETECT_CN0_DBHZ = 35.0
ABSENT_CN0_DBHZ = 25.0


def _key(msg: Any) -> tuple[int, str, int]:
    return int(msg.burst_index), str(msg.antenna_id), int(msg.prn)


def read_tracks(bag: str | Path, topic: str) -> dict[tuple[int, str, int], Any]:
    """All SatTrack messages of ``topic`` keyed by (burst_index, antenna_id, prn)."""
    with BagReader(bag) as reader:
        return {_key(m): m for _, _, _, m in reader.messages([topic])}


def score_tracks(estimates: dict[tuple[int, str, int], Any], truth: dict[tuple[int, str, int], Any]) -> dict[str, float]:
    """The figures of the module docstring from keyed estimate and truth SatTracks."""
    def true_cn0(m: Any) -> float:
        return float(m.cn0_dbhz) if int(m.status) == STATUS_TRACKED and np.isfinite(m.cn0_dbhz) else -np.inf

    strong = [k for k, m in truth.items() if true_cn0(m) >= DETECT_CN0_DBHZ]
    tracked = {k: m for k, m in estimates.items() if int(m.status) == STATUS_TRACKED}
    detected = sum(1 for k in strong if k in tracked)
    false = sum(1 for k in tracked if k not in truth or true_cn0(truth[k]) < ABSENT_CN0_DBHZ)
    nees_phase, nees_phase_all, nees_dop, nees_code, ratios = [], [], [], [], []
    slips = 0
    scored = 0
    for k, est in tracked.items():
        tr = truth.get(k)
        if tr is None or true_cn0(tr) < ABSENT_CN0_DBHZ:
            continue
        tt = np.asarray(tr.t_rel_s)
        inside = (np.asarray(est.t_rel_s) >= tt[0]) & (np.asarray(est.t_rel_s) <= tt[-1])
        if not inside.any():
            continue
        t = np.asarray(est.t_rel_s)[inside]

        def at(name: str, est: Any = est, inside: np.ndarray = inside) -> np.ndarray:
            return np.asarray(getattr(est, name))[inside]

        phase_err = at("carrier_phase_cycles") - np.interp(t, tt, np.asarray(tr.carrier_phase_cycles))
        phase_err -= 0.5 * np.round(2.0 * np.median(phase_err))
        levels = np.round(2.0 * phase_err)
        slipped = bool(levels.max() != levels.min())
        slips += slipped
        scored += 1
        z_phase = phase_err / at("carrier_phase_sigma_cycles")
        nees_phase_all.append(z_phase**2)
        if not slipped:
            nees_phase.append(z_phase**2)
            cn0 = 10.0 ** (true_cn0(tr) / 10.0)
            t_burst = float(tt[-1] - tt[0])
            ratios.append(2.0 * np.pi * abs(float(np.mean(phase_err))) / np.sqrt(1.0 / (2.0 * cn0 * t_burst)))
        dop_err = at("doppler_hz") - np.interp(t, tt, np.asarray(tr.doppler_hz))
        nees_dop.append((dop_err / at("doppler_sigma_hz")) ** 2)
        # the code advances ~1023 chips per ms: interpolate the code minus the nominal chip ramp
        slow = np.unwrap(np.asarray(tr.code_phase_chips) - CA_CHIP_RATE_HZ * tt, period=CA_CODE_LENGTH)
        code_err = at("code_phase_chips") - (np.interp(t, tt, slow) + CA_CHIP_RATE_HZ * t)
        code_err -= CA_CODE_LENGTH * np.round(code_err / CA_CODE_LENGTH)
        nees_code.append((code_err / at("code_phase_sigma_chips")) ** 2)

    def mean_of(chunks: list[np.ndarray]) -> float:
        return float(np.mean(np.concatenate(chunks))) if chunks else float("nan")

    return {
        "n_truth_strong": float(len(strong)),
        "detection_rate": detected / len(strong) if strong else float("nan"),
        "n_tracked": float(len(tracked)),
        "false_track_fraction": false / len(tracked) if tracked else 0.0,
        "n_scored": float(scored),
        "phase_nees_mean": mean_of(nees_phase),
        "phase_nees_mean_all": mean_of(nees_phase_all),
        "phase_mean_error_ratio_rms": float(np.sqrt(np.mean(np.square(ratios)))) if ratios else float("nan"),
        "slip_fraction": slips / scored if scored else float("nan"),
        "doppler_nees_mean": mean_of(nees_dop),
        "code_nees_mean": mean_of(nees_code),
    }


def score_bag(bag: str | Path, estimate_topic: str = "/gnss/tracks") -> dict[str, float]:
    """:func:`score_tracks` of a bag holding both ``estimate_topic`` and ``/truth/tracks``."""
    return score_tracks(read_tracks(bag, estimate_topic), read_tracks(bag, "/truth/tracks"))
