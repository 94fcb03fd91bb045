"""``spin-att export-if BAG --out DIR``: the bag's /rf/bursts as raw IF files + a JSON sidecar.

Writes ``DIR/<antenna_id>.bin`` (bursts concatenated in time order; ``real-int8`` = GNSS-SDR
``item_type: byte`` or ``complex-int8`` = ``ibyte``) and ``DIR/rawif.json`` (see README.md,
"Raw IF formats"). ``spin-att import-if DIR/*.bin --sidecar DIR/rawif.json`` rebuilds the bursts
byte for byte.
"""
from __future__ import annotations

import argparse
import itertools
import json
import re
from pathlib import Path
from typing import Any

from spin_att_nodes.cli._output import removed_on_failure
from spin_att_nodes.cli._progress import progress
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ENCODING_COMPLEX, RF_BURST, ns_to_gps_s, rf_burst_samples
from spin_att_nodes.io.rawif import ENCODINGS, RawIfError, write_raw
from spin_att_nodes.io.typestore import stamp_ns

COMMAND = "export-if"
HELP = "write the RF bursts of a bag as one raw IF file per antenna plus a JSON sidecar"
SIDECAR_NAME = "rawif.json"
SIDECAR_FORMAT = "spin_att raw IF sidecar 1"
BURST_TOPIC = "/rf/bursts"
_STATIC_FIELDS = ("sample_rate_hz", "center_frequency_hz", "if_frequency_hz", "encoding", "bits_per_sample",
                  "eci_epoch_gps_s")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="input rosbag2 bag with /rf/bursts")
    parser.add_argument("--out", type=Path, required=True, help="output directory (created; must be empty)")
    parser.add_argument("--topic", default=BURST_TOPIC, help=f"burst topic (default {BURST_TOPIC})")


def _file_name(antenna_id: str) -> str:
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", antenna_id)
    return f"{safe or 'antenna'}.bin"


def run(args: argparse.Namespace) -> int:
    """Export; a failure leaves ``--out`` as it was."""
    out: Path = args.out
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RawIfError(f"--out: {out} exists and is not an empty directory")
    with removed_on_failure(out):
        return _export(args, out)


def _export(args: argparse.Namespace, out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    static: dict[str, Any] | None = None
    bursts: list[dict[str, Any]] = []
    files: dict[str, Path] = {}
    offset = 0
    with BagReader(args.bag) as reader:
        if args.topic not in reader.topics:
            raise RawIfError(f"{args.bag}: no topic {args.topic}")
        total = reader.topics[args.topic][1]
        for _, typename, _, msg in progress(reader.messages([args.topic]), total, "export-if", "burst"):
            if typename != RF_BURST:
                raise RawIfError(f"{args.bag}: {args.topic} has type {typename}, expected {RF_BURST}")
            this = {k: getattr(msg, k) for k in _STATIC_FIELDS}
            this["antenna_ids"] = list(msg.antenna_ids)
            this["antenna_positions_body_m"] = [float(v) for v in msg.antenna_positions_body_m]
            this = {k: (v.item() if hasattr(v, "item") else v) for k, v in this.items()}
            if static is None:
                static = this
                files = {a: out / _file_name(a) for a in static["antenna_ids"]}
                if len(set(files.values())) != len(files):
                    raise RawIfError(f"antenna_ids: {static['antenna_ids']} do not give distinct file names")
            elif this != static:
                changed = sorted(k for k in this if this[k] != static[k])
                raise RawIfError(f"{args.bag}: burst {msg.burst_index} changes {', '.join(changed)}; "
                                 "one raw file cannot hold it")
            samples = rf_burst_samples(msg)
            enc = "complex-int8" if int(msg.encoding) == ENCODING_COMPLEX else "real-int8"
            for i, antenna in enumerate(static["antenna_ids"]):
                write_raw(files[antenna], samples[i], enc, append=bool(bursts))
            t_ns = stamp_ns(msg)
            n = int(msg.samples_per_antenna)
            bursts.append({"burst_index": int(msg.burst_index), "start_ns": t_ns, "start_gps_s": ns_to_gps_s(t_ns),
                           "sample_offset": offset, "samples": n})
            offset += n
    if static is None:
        raise RawIfError(f"{args.bag}: {args.topic} holds no bursts")
    enc_name = "complex-int8" if static["encoding"] == ENCODING_COMPLEX else "real-int8"
    fs = float(static["sample_rate_hz"])
    half_sample_ns = 0.5e9 / fs
    contiguous = all(
        abs(b["start_ns"] + b["samples"] / fs * 1e9 - nxt["start_ns"]) <= half_sample_ns
        for b, nxt in itertools.pairwise(bursts)
    )
    sidecar = {
        "format": SIDECAR_FORMAT,
        "encoding": enc_name,
        "item_type": ENCODINGS[enc_name].item_type,
        "sample_rate_hz": fs,
        "if_frequency_hz": float(static["if_frequency_hz"]),
        "center_frequency_hz": float(static["center_frequency_hz"]),
        "bits_per_sample": int(static["bits_per_sample"]),
        "eci_epoch_gps_s": float(static["eci_epoch_gps_s"]),
        "contiguous": contiguous,
        "antennas": [
            {"id": a, "file": files[a].name, "position_body_m": static["antenna_positions_body_m"][3 * i : 3 * i + 3]}
            for i, a in enumerate(static["antenna_ids"])
        ],
        "bursts": bursts,
    }
    (out / SIDECAR_NAME).write_text(json.dumps(sidecar, indent=1) + "\n")
    print(f"export-if: {len(bursts)} bursts, {offset} samples per antenna -> {out}")
    return 0
