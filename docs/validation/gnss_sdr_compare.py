"""Compare GNSS-SDR's acquisition and tracking of a spin_att export-if file with the bag's truth.

By-hand peer check (docs/validation/gnss-sdr.md), not part of the package or its tests.

Inputs: the simulated bag (``/truth/tracks`` of one antenna), the export-if sidecar
(``rawif.json``: sample rate, start time) and a GNSS-SDR run directory holding the tracking
dumps ``trk_ch_<n>.dat`` (``Tracking_1C.dump=true``, ``dump_mat=false``) and the glog file
``gnss-sdr.INFO`` (acquisition results). Prints a Markdown table per PRN.

The dump layout is GNSS-SDR 0.0.17's ``dll_pll_veml_tracking::log_data`` (96 bytes per
correlation interval, little-endian); ``TRK_DTYPE`` names the fields. The next code period of
the prompt replica starts at input sample ``PRN_start_sample_count + rem_code_phase_samples``
(conditioner output samples, which lag the file by the input filter's group delay, ``(taps -
1) / 2`` samples for the linear-phase FIR of Freq_Xlating_Fir_Filter: ``--filter-taps``), so
the true code phase at that instant is the tracking code-phase error (mod 1023).

Usage:
    python gnss_sdr_compare.py BAG SIDECAR RUN_DIR [--antenna A] [--settle-s 1.0] [--filter-taps 31]
"""
from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import CA_CHIP_RATE_HZ, CA_CODE_LENGTH
from spin_att_nodes.io.bag import BagReader

TRK_DTYPE = np.dtype([
    ("abs_VE", "<f4"), ("abs_E", "<f4"), ("abs_P", "<f4"), ("abs_L", "<f4"), ("abs_VL", "<f4"),
    ("prompt_I", "<f4"), ("prompt_Q", "<f4"), ("PRN_start_sample_count", "<u8"),
    ("acc_carrier_phase_rad", "<f4"), ("carrier_doppler_hz", "<f4"), ("carrier_doppler_rate_hz_s", "<f4"),
    ("code_freq_chips", "<f4"), ("code_freq_rate_chips", "<f4"), ("carr_error_hz", "<f4"),
    ("carr_error_filt_hz", "<f4"), ("code_error_chips", "<f4"), ("code_error_filt_chips", "<f4"),
    ("CN0_SNV_dB_Hz", "<f4"), ("carrier_lock_test", "<f4"), ("rem_code_phase_samples", "<f4"),
    ("sample_counter", "<f8"), ("PRN", "<u4"),
])
"""One record of a GNSS-SDR 0.0.17 tracking dump (96 bytes)."""

_ACQ = re.compile(r"(positive|negative) acquisition, satellite G\s*(\d+), sample_stamp (\d+), "
                  r"test statistics value ([\d.eE+-]+), test statistics threshold ([\d.eE+-]+), "
                  r"code phase (\d+), doppler (-?\d+)")


@dataclass(frozen=True)
class Truth:
    """Truth of one PRN and antenna on the 1 ms grid of /truth/tracks (absolute GPS seconds)."""

    t_gps_s: NDArray[np.float64]
    doppler_hz: NDArray[np.float64]
    code_phase_chips: NDArray[np.float64]
    cn0_dbhz: NDArray[np.float64]
    visible: bool


def read_truth(bag: Path, antenna: str) -> dict[int, Truth]:
    """Concatenate each PRN's /truth/tracks of ``antenna`` in time order."""
    parts: dict[int, list[tuple[NDArray[np.float64], ...]]] = {}
    visible: dict[int, bool] = {}
    with BagReader(bag) as reader:
        for _, _, _, msg in reader.messages(["/truth/tracks"]):
            if msg.antenna_id != antenna:
                continue
            t0 = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            t = t0 + np.asarray(msg.t_rel_s, dtype=np.float64)
            parts.setdefault(msg.prn, []).append(
                (t, np.asarray(msg.doppler_hz), np.asarray(msg.code_phase_chips), np.full(t.size, msg.cn0_dbhz)))
            visible[msg.prn] = visible.get(msg.prn, False) or msg.status == 0
    out = {}
    for prn, chunks in parts.items():
        t, d, c, n = (np.concatenate(x) for x in zip(*chunks, strict=True))
        order = np.argsort(t)
        out[prn] = Truth(t[order], d[order], c[order], n[order], visible[prn])
    return out


def truth_code_phase(truth: Truth, t_gps_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """True code phase (chips, [0, 1023)) at arbitrary times inside the truth grid.

    From the previous grid point, the phase advances at the chip rate scaled by (1 + code
    Doppler); the code Doppler term over < 1 ms is below 0.004 chip and is included anyway.
    """
    k = np.clip(np.searchsorted(truth.t_gps_s, t_gps_s, side="right") - 1, 0, truth.t_gps_s.size - 1)
    dt = t_gps_s - truth.t_gps_s[k]
    rate = CA_CHIP_RATE_HZ * (1.0 + truth.doppler_hz[k] / 1575.42e6)
    return np.mod(truth.code_phase_chips[k] + rate * dt, CA_CODE_LENGTH)


def read_tracking(run_dir: Path) -> dict[int, NDArray[np.void]]:
    """All tracking-dump records per PRN (a PRN tracked on several channels is merged)."""
    per_prn: dict[int, list[NDArray[np.void]]] = {}
    for path in sorted(run_dir.glob("trk_ch_*.dat")):
        rec = np.fromfile(path, dtype=TRK_DTYPE)
        for prn in np.unique(rec["PRN"]):
            per_prn.setdefault(int(prn), []).append(rec[rec["PRN"] == prn])
    return {p: np.sort(np.concatenate(r), order="sample_counter") for p, r in per_prn.items()}


def read_acquisitions(log: Path) -> dict[int, list[tuple[bool, int, float, float, int, int]]]:
    """Acquisition attempts per PRN: (positive, sample_stamp, statistic, threshold, code_phase, doppler_hz)."""
    out: dict[int, list[tuple[bool, int, float, float, int, int]]] = {}
    for m in _ACQ.finditer(log.read_text(errors="replace")):
        out.setdefault(int(m[2]), []).append(
            (m[1] == "positive", int(m[3]), float(m[4]), float(m[5]), int(m[6]), int(m[7])))
    return out


def wrap_chips(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Code phase difference wrapped to [-511.5, 511.5) chips."""
    return np.mod(x + CA_CODE_LENGTH / 2, CA_CODE_LENGTH) - CA_CODE_LENGTH / 2


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("sidecar", type=Path)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--antenna", default="A")
    ap.add_argument("--settle-s", type=float, default=1.0, help="skip this long after tracking starts")
    ap.add_argument("--filter-taps", type=int, default=31, help="InputFilter.number_of_taps (group delay)")
    args = ap.parse_args()
    side = json.loads(args.sidecar.read_text())
    if not side["contiguous"]:
        raise SystemExit("gnss_sdr_compare: the export is not contiguous (simulate --continuous)")
    fs = float(side["sample_rate_hz"])
    t_start = float(side["bursts"][0]["start_gps_s"])
    truth = read_truth(args.bag, args.antenna)
    trk = read_tracking(args.run_dir)
    acq = read_acquisitions(args.run_dir / "gnss-sdr.INFO")
    print("| PRN | visible | truth C/N0 dB-Hz | acquired (t s, Doppler Hz; truth) | tracked s "
          "| GNSS-SDR C/N0 median | C/N0 diff dB | Doppler error mean Hz | Doppler error RMS Hz "
          "| code phase error mean chip | code error SD chip | lock test median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    summary = []
    for prn in sorted(set(truth) | set(trk) | {p for p, a in acq.items() if any(x[0] for x in a)}):
        tr = truth.get(prn)
        vis = "yes" if tr is not None and tr.visible else "no"
        pos = [a for a in acq.get(prn, []) if a[0]]
        if pos:
            t_acq = pos[0][1] / fs
            td = np.interp(t_start + t_acq, tr.t_gps_s, tr.doppler_hz) if tr is not None else np.nan
            acq_txt = f"yes ({t_acq:.2f}, {pos[0][5]}; {td:.0f})"
        else:
            acq_txt = f"no ({len(acq.get(prn, []))} tries)"
        if prn not in trk or tr is None:
            cn0_truth = f"{np.mean(tr.cn0_dbhz):.2f}" if tr is not None and tr.visible else "-"
            print(f"| {prn} | {vis} | {cn0_truth} | {acq_txt} | 0 | - | - | - | - | - | - | - |")
            continue
        r = trk[prn]
        t_rec = t_start + r["sample_counter"] / fs
        keep = (t_rec >= t_rec[0] + args.settle_s) & (t_rec <= tr.t_gps_s[-1])
        r, t_rec = r[keep], t_rec[keep]
        t_mid = t_rec + 0.5e-3
        dopp_err = r["carrier_doppler_hz"] - np.interp(t_mid, tr.t_gps_s, tr.doppler_hz)
        delay_samples = 0.5 * (args.filter_taps - 1)
        t_next = t_start + (r["PRN_start_sample_count"].astype(np.float64) + r["rem_code_phase_samples"]
                            - delay_samples) / fs
        code_err = wrap_chips(truth_code_phase(tr, t_next))
        cn0_t = float(np.mean(np.interp(t_rec, tr.t_gps_s, tr.cn0_dbhz)))
        cn0_g = float(np.median(r["CN0_SNV_dB_Hz"]))
        lock = float(np.median(r["carrier_lock_test"]))
        summary.append((prn, cn0_t, cn0_g))
        print(f"| {prn} | {vis} | {cn0_t:.2f} | {acq_txt} | {t_rec[-1] - t_rec[0]:.1f} | {cn0_g:.2f} "
              f"| {cn0_g - cn0_t:+.2f} | {np.mean(dopp_err):+.2f} | {np.sqrt(np.mean(dopp_err**2)):.2f} "
              f"| {np.mean(code_err):+.3f} | {np.std(code_err):.3f} | {lock:.2f} |")
    if summary:
        d = np.array([g - t for _, t, g in summary])
        print(f"\nC/N0 GNSS-SDR - truth over {len(d)} PRNs: mean {np.mean(d):+.2f} dB, "
              f"min {np.min(d):+.2f}, max {np.max(d):+.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
