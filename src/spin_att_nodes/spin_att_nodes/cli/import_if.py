"""``spin-att import-if FILES... --out BAG``: raw IF files (one per antenna) -> an RfBurst bag.

The files are cut into bursts of ``--burst-length-s`` every ``--burst-period-s`` from
``--start-gps-s``/``--start-utc``, or as listed in ``--burst-times`` (CSV or an export-if
sidecar); ``--sidecar`` takes every setting from an export-if sidecar. A capture shorter than one
burst becomes one burst of all its samples. ``--nav`` adds /gps/ephemeris (records whose fit
interval overlaps the capture), ``--receiver-state`` adds /nav/receiver_state from a CSV.
Formats: README.md, "Raw IF formats".
"""
from __future__ import annotations

import argparse
import csv
import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np

from spin_att_nodes.cli._output import removed_on_failure
from spin_att_nodes.cli._progress import progress
from spin_att_nodes.cli.export_if import SIDECAR_FORMAT
from spin_att_nodes.constants import F_L1_HZ
from spin_att_nodes.gnss.ephemeris import EphemerisError, read_rinex_nav, rinex_leap_seconds
from spin_att_nodes.io import gpstime
from spin_att_nodes.io.bag import BagWriter
from spin_att_nodes.io.convert import (
    GPS_EPHEMERIS,
    RECEIVER_STATE,
    RF_BURST,
    ephemeris_to_msg,
    ns_to_gps_s,
    receiver_state_to_msg,
    rf_burst_to_msg,
)
from spin_att_nodes.io.rawif import ENCODINGS, RawIfError, infer_bits_per_sample, read_raw, samples_in_file
from spin_att_nodes.io.typestore import ros_stamp_ns, stamp_ns

COMMAND = "import-if"
HELP = "turn raw IF files (one per antenna) into a bag of RF bursts, with ephemeris and receiver state"
NS_PER_S = 1_000_000_000
GPS_EPOCH_UTC = datetime(1980, 1, 6, tzinfo=UTC)
RECEIVER_COLUMNS = ("t_gps_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s")
RECEIVER_OPTIONAL = {"sigma_pos_m": 10.0, "sigma_vel_m_s": 0.1, "clock_bias_s": 0.0, "clock_drift_s_s": 0.0}
"""Optional receiver-state CSV columns and the value used when a column is absent."""


@dataclass(frozen=True)
class BurstPlan:
    """One burst to cut: stamp of its first sample, its first sample in the files, its length."""

    burst_index: int
    start_ns: int
    sample_offset: int
    samples: int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, help="raw IF files, one per antenna")
    parser.add_argument("--out", type=Path, required=True, help="output bag (must not exist)")
    parser.add_argument("--sidecar", type=Path, help="export-if sidecar JSON: default for every setting below")
    parser.add_argument("--antenna-ids", nargs="+", help="one id per file (default A, B, ...)")
    parser.add_argument("--antenna-positions-body-m", nargs="+", type=float,
                        help="x y z per antenna in frame body, m (default zeros)")
    parser.add_argument("--sample-rate-hz", type=float, help="sample rate, Hz")
    parser.add_argument("--if-hz", type=float, help="intermediate frequency of the carrier, Hz (0 for zero-IF)")
    parser.add_argument("--center-frequency-hz", type=float, help=f"RF the front end is tuned to (default {F_L1_HZ:.0f})")
    parser.add_argument("--encoding", choices=sorted(ENCODINGS), help="sample layout of the files")
    parser.add_argument("--bits-per-sample", type=int, help="quantiser bits (default: inferred from the first burst)")
    start = parser.add_mutually_exclusive_group()
    start.add_argument("--start-gps-s", help="GPS time of the first sample, s since 1980-01-06")
    start.add_argument("--start-utc", help="UTC of the first sample, ISO 8601 (e.g. 2021-11-25T00:40:00)")
    parser.add_argument("--eci-epoch-gps-s", help="epoch of frame eci (default: the start time)")
    parser.add_argument("--burst-length-s", type=float, help="burst length L, s (default: the whole capture)")
    parser.add_argument("--burst-period-s", type=float, help="burst period P, s (default: L, i.e. back to back)")
    parser.add_argument("--burst-times", type=Path,
                        help="CSV start_gps_s[,sample_offset,samples] per burst, or an export-if sidecar")
    parser.add_argument("--nav", type=Path, help="RINEX 2/3 GPS navigation file -> /gps/ephemeris")
    parser.add_argument("--receiver-state", type=Path, help="receiver-state CSV -> /nav/receiver_state")


def parse_time_ns(text: str, name: str) -> int:
    """Decimal seconds (text) to int ns without float rounding.

    Raises:
        ValueError: not a number (names ``name``).
    """
    try:
        value = Decimal(text.strip())
    except InvalidOperation:
        raise ValueError(f"{name}: not a number of seconds: {text!r}") from None
    if not value.is_finite():
        raise ValueError(f"{name}: not finite: {text!r}")
    return int((value * NS_PER_S).to_integral_value())


def utc_to_gps_ns(text: str) -> int:
    """ISO 8601 UTC (naive = UTC) to GPS int ns, with the leap-second table of :mod:`.io.gpstime`.

    Raises:
        ValueError: unparsable, or before the GPS epoch.
    """
    try:
        utc = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"--start-utc: not an ISO 8601 time: {text!r}") from None
    utc = utc.replace(tzinfo=UTC) if utc.tzinfo is None else utc.astimezone(UTC)
    if utc < GPS_EPOCH_UTC:
        raise ValueError(f"--start-utc: {text!r} is before the GPS epoch 1980-01-06")
    return gpstime.utc_to_gps_ns(utc)


_SIDECAR_NUMBERS = ("sample_rate_hz", "if_frequency_hz", "center_frequency_hz", "eci_epoch_gps_s")
_BURST_FIELDS = ("burst_index", "start_ns", "sample_offset", "samples")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _load_sidecar(path: Path) -> dict[str, Any]:
    """Read and validate an export-if sidecar: every field present has the right type (RawIfError names it)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise RawIfError(f"{path}: cannot read sidecar: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != SIDECAR_FORMAT:
        raise RawIfError(f"{path}: not an export-if sidecar (format {SIDECAR_FORMAT!r})")
    for key in _SIDECAR_NUMBERS:
        if key in data and not _is_number(data[key]):
            raise RawIfError(f"{path}: {key}: must be a finite number, got {data[key]!r}")
    if "sample_rate_hz" in data and not data["sample_rate_hz"] > 0:
        raise RawIfError(f"{path}: sample_rate_hz: must be > 0, got {data['sample_rate_hz']!r}")
    if "encoding" in data and (not isinstance(data["encoding"], str) or data["encoding"] not in ENCODINGS):
        raise RawIfError(f"{path}: encoding: unknown raw IF encoding {data['encoding']!r}")
    if "bits_per_sample" in data and not (_is_int(data["bits_per_sample"]) and 1 <= data["bits_per_sample"] <= 8):
        raise RawIfError(f"{path}: bits_per_sample: must be an integer 1..8, got {data['bits_per_sample']!r}")
    antennas = data.get("antennas", [])
    if not isinstance(antennas, list) or not all(
        isinstance(a, dict) and isinstance(a.get("id"), str) and isinstance(a.get("position_body_m"), list)
        and len(a["position_body_m"]) == 3 and all(_is_number(v) for v in a["position_body_m"]) for a in antennas
    ):
        raise RawIfError(f"{path}: antennas: must be a list of {{id: string, position_body_m: [x, y, z]}}")
    if "bursts" in data:
        bursts = data["bursts"]
        if not isinstance(bursts, list) or not bursts:
            raise RawIfError(f"{path}: bursts: must be a non-empty list")
        for i, b in enumerate(bursts):
            if not isinstance(b, dict) or not all(_is_int(b.get(k)) for k in _BURST_FIELDS):
                raise RawIfError(f"{path}: bursts[{i}]: needs integers {', '.join(_BURST_FIELDS)}, got {b!r}"[:300])
    return data


def _sidecar_bursts(side: dict[str, Any], path: Path) -> list[BurstPlan]:
    if "bursts" not in side:
        raise RawIfError(f"{path}: the sidecar lists no bursts")
    return [BurstPlan(*(int(b[k]) for k in _BURST_FIELDS)) for b in side["bursts"]]


def _csv_bursts(path: Path, start_ns: int | None, fs: float, length_s: float | None) -> list[BurstPlan]:
    rows = []
    with open(path, newline="") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            if not row or row[0].lstrip().startswith("#") or row[0].strip() == "start_gps_s":
                continue
            rows.append((lineno, row))
    if not rows:
        raise RawIfError(f"{path}: no bursts listed")
    plans = []
    for k, (lineno, row) in enumerate(rows):
        t_ns = parse_time_ns(row[0], f"{path}:{lineno}")
        if len(row) >= 3:
            offset, n = int(row[1]), int(row[2])
        elif start_ns is None or length_s is None:
            raise RawIfError(f"{path}:{lineno}: a start time alone needs --start-gps-s/--start-utc and --burst-length-s")
        else:
            offset, n = round((t_ns - start_ns) / NS_PER_S * fs), round(length_s * fs)
            t_ns = start_ns + round(offset / fs * NS_PER_S)
        plans.append(BurstPlan(k, t_ns, offset, n))
    return plans


def periodic_bursts(start_ns: int, fs: float, total: int, length_s: float | None, period_s: float | None) -> list[BurstPlan]:
    """Bursts of ``length_s`` every ``period_s`` from a continuous capture of ``total`` samples.

    A capture shorter than one burst (or no ``length_s``) gives one burst of all samples.

    Raises:
        ValueError: non-positive length or period, or a burst longer than its period.
    """
    if length_s is None:
        return [BurstPlan(0, start_ns, 0, total)]
    if not length_s > 0.0:
        raise ValueError(f"--burst-length-s: must be > 0, got {length_s}")
    period = length_s if period_s is None else period_s
    if not period >= length_s:
        raise ValueError(f"--burst-period-s: must be >= the burst length {length_s}, got {period}")
    n = round(length_s * fs)
    if total <= n:
        return [BurstPlan(0, start_ns, 0, total)]
    plans = []
    k = 0
    while (offset := round(k * period * fs)) + n <= total:
        plans.append(BurstPlan(k, start_ns + round(offset / fs * NS_PER_S), offset, n))
        k += 1
    return plans


def read_receiver_states(path: Path) -> list[Any]:
    """ReceiverState messages from a CSV with a header row (see README.md, "Raw IF formats").

    Raises:
        ValueError: a required column is missing or a value is not a number (names file and line).
    """
    with open(path, newline="") as fh:
        reader = csv.DictReader(line for line in fh if not line.lstrip().startswith("#"))
        names = [c.strip() for c in (reader.fieldnames or [])]
        missing = [c for c in RECEIVER_COLUMNS if c not in names]
        if missing:
            raise ValueError(f"{path}: receiver-state CSV lacks column(s) {', '.join(missing)}")
        msgs = []
        for lineno, raw in enumerate(reader, start=2):
            row = {k.strip(): v for k, v in raw.items() if k is not None}
            try:
                vals = {c: float(row[c]) for c in (*RECEIVER_COLUMNS[1:], *RECEIVER_OPTIONAL) if row.get(c, "").strip()}
            except ValueError:
                raise ValueError(f"{path}:{lineno}: receiver state value is not a number") from None
            full = {**RECEIVER_OPTIONAL, **vals}
            msgs.append(receiver_state_to_msg(
                parse_time_ns(row["t_gps_s"], f"{path}:{lineno}"),
                [full["x_m"], full["y_m"], full["z_m"]], [full["vx_m_s"], full["vy_m_s"], full["vz_m_s"]],
                full["clock_bias_s"], full["clock_drift_s_s"],
                np.eye(3) * full["sigma_pos_m"] ** 2, np.eye(3) * full["sigma_vel_m_s"] ** 2,
            ))
    return msgs


def _setting(args: argparse.Namespace, side: dict[str, Any], arg: str, key: str, default: Any = None) -> Any:
    value = getattr(args, arg)
    if value is None:
        value = side.get(key, default)
    return value


def run(args: argparse.Namespace) -> int:
    side = _load_sidecar(args.sidecar) if args.sidecar else {}
    side_antennas = side.get("antennas", [])
    n_files = len(args.files)
    antenna_ids = args.antenna_ids or [a["id"] for a in side_antennas] or [chr(ord("A") + i) for i in range(n_files)]
    if len(antenna_ids) != n_files:
        raise ValueError(f"--antenna-ids: {len(antenna_ids)} ids for {n_files} files")
    positions = args.antenna_positions_body_m
    if positions is None:
        positions = [v for a in side_antennas for v in a["position_body_m"]] or [0.0] * (3 * n_files)
    if len(positions) != 3 * n_files:
        raise ValueError(f"--antenna-positions-body-m: expected {3 * n_files} values (x y z per file), got {len(positions)}")
    fs = _setting(args, side, "sample_rate_hz", "sample_rate_hz")
    if_hz = _setting(args, side, "if_hz", "if_frequency_hz")
    enc = _setting(args, side, "encoding", "encoding")
    center_hz = _setting(args, side, "center_frequency_hz", "center_frequency_hz", F_L1_HZ)
    for name, value in (("--sample-rate-hz", fs), ("--if-hz", if_hz), ("--encoding", enc)):
        if value is None:
            raise ValueError(f"{name}: required (or give --sidecar)")
    if not (math.isfinite(fs) and fs > 0.0):
        raise ValueError(f"--sample-rate-hz: must be finite and > 0, got {fs}")
    for name, value in (("--if-hz", if_hz), ("--center-frequency-hz", center_hz)):
        if not math.isfinite(value):
            raise ValueError(f"{name}: must be finite, got {value}")
    if enc not in ENCODINGS:
        raise RawIfError(f"--encoding: unknown raw IF encoding {enc!r}")
    totals = {samples_in_file(f, enc) for f in args.files}
    if len(totals) != 1:
        raise RawIfError(f"files: antennas hold different sample counts {sorted(totals)}")
    total = totals.pop()

    start_ns: int | None = None
    if args.start_gps_s is not None:
        start_ns = parse_time_ns(args.start_gps_s, "--start-gps-s")
    elif args.start_utc is not None:
        start_ns = utc_to_gps_ns(args.start_utc)
    if args.burst_times is not None:
        if args.burst_times.suffix == ".json":
            plans = _sidecar_bursts(_load_sidecar(args.burst_times), args.burst_times)
        else:
            plans = _csv_bursts(args.burst_times, start_ns, fs, args.burst_length_s)
    elif side and args.burst_length_s is None and start_ns is None:
        plans = _sidecar_bursts(side, args.sidecar)
    elif start_ns is None:
        raise ValueError("--start-gps-s: required (or --start-utc, --burst-times, --sidecar)")
    else:
        plans = periodic_bursts(start_ns, fs, total, args.burst_length_s, args.burst_period_s)
    if not plans:
        raise RawIfError(f"{args.files[0]}: no burst fits in the {total} samples of the files")
    for p in plans:
        if p.sample_offset < 0 or p.samples <= 0 or p.sample_offset + p.samples > total:
            raise RawIfError(f"burst {p.burst_index}: samples {p.sample_offset}..{p.sample_offset + p.samples} "
                             f"outside the {total} in the files")
    if args.eci_epoch_gps_s is not None:
        eci_epoch = ns_to_gps_s(parse_time_ns(args.eci_epoch_gps_s, "--eci-epoch-gps-s"))
    else:
        eci_epoch = float(side.get("eci_epoch_gps_s", ns_to_gps_s(plans[0].start_ns if start_ns is None else start_ns)))
    bits = _setting(args, side, "bits_per_sample", "bits_per_sample")

    span_gps_s = (ns_to_gps_s(plans[0].start_ns), ns_to_gps_s(plans[-1].start_ns) + plans[-1].samples / fs)
    ephemerides = []
    if args.nav is not None:
        ephemerides = [e for e in read_rinex_nav(args.nav)
                       if e.toe_gps_s - e.fit_half_s <= span_gps_s[1] and e.toe_gps_s + e.fit_half_s >= span_gps_s[0]]
        if not ephemerides:
            raise EphemerisError(f"{args.nav}: no healthy record covers the capture (GPS s {span_gps_s[0]:.0f} "
                                 f"to {span_gps_s[1]:.0f})")
    states = read_receiver_states(args.receiver_state) if args.receiver_state is not None else []
    first_ns = min([plans[0].start_ns] + [stamp_ns(s) for s in states])

    leap_source = None
    if args.nav is not None:
        _, leap_source = gpstime.leap_seconds_for(plans[0].start_ns, rinex_leap_seconds(args.nav), str(args.nav))
    with removed_on_failure(args.out), BagWriter(args.out) as writer:
        writer.leap_seconds_source = leap_source or writer.leap_seconds_source
        for eph in ephemerides:
            writer.write("/gps/ephemeris", GPS_EPHEMERIS, ephemeris_to_msg(eph), gpstime.gps_to_ros_ns(first_ns))
        for state in states:
            writer.write("/nav/receiver_state", RECEIVER_STATE, state, ros_stamp_ns(state))
        for plan in progress(plans, len(plans), "import-if", "burst"):
            samples = np.stack([read_raw(f, enc, plan.sample_offset, plan.samples) for f in args.files])
            if bits is None:
                bits = 8 if ENCODINGS[enc].dtype != "i1" else infer_bits_per_sample(samples)
            msg = rf_burst_to_msg(plan.start_ns, plan.burst_index, eci_epoch, fs, center_hz, if_hz, bits,
                                  antenna_ids, positions, samples)
            writer.write("/rf/bursts", RF_BURST, msg, ros_stamp_ns(msg))
    print(f"import-if: {len(plans)} bursts of {plans[0].samples} samples x {n_files} antennas, "
          f"{len(ephemerides)} ephemerides, {len(states)} receiver states -> {args.out}")
    return 0
