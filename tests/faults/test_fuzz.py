"""Property-based fuzzing (hypothesis, derandomized: the same examples on every run).

* message decoding: random bytes and mutated valid CDR of every graph type decode or raise the
  decoder's own error (``SerdeError``), never anything else;
* parameter validation: random values for every stage parameter give a valid config (finite
  floats) or one ``ConfigError`` line;
* import-if inputs: mutated export-if sidecars and random burst-times CSV files are accepted or
  refused with one ``RawIfError``/``ValueError`` line.

The number of examples is bounded (``max_examples``, x ``SPIN_ATT_FAULTS_SCALE`` in ``make faults``).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from faultlib import SCALE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.serde import SerdeError

from spin_att_nodes.cli.import_if import _csv_bursts, _load_sidecar, _sidecar_bursts
from spin_att_nodes.io.rawif import RawIfError
from spin_att_nodes.io.samplebag import SAMPLE_TOPICS, random_message
from spin_att_nodes.io.typestore import deserialize, serialize
from spin_att_nodes.pipeline.config import ConfigError, config_from_mapping
from spin_att_nodes.pipeline.registry import GRAPH

FUZZ = settings(max_examples=60 * SCALE, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])
TYPES = sorted(set(SAMPLE_TOPICS.values()))
VALID = {t: serialize(random_message(t, np.random.default_rng(3), seq_len=4), t) for t in TYPES}
SIDECAR = {
    "format": "spin_att raw IF sidecar 1", "encoding": "real-int8", "item_type": "byte",
    "sample_rate_hz": 5714000.0, "if_frequency_hz": 1405000.0, "center_frequency_hz": 1575420000.0,
    "bits_per_sample": 2, "eci_epoch_gps_s": 1e9, "contiguous": False,
    "antennas": [{"id": "A", "file": "A.bin", "position_body_m": [0.15, 0.0, 0.0]}],
    "bursts": [{"burst_index": 0, "start_ns": 10**18, "start_gps_s": 1e9, "sample_offset": 0, "samples": 100}],
}
JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=6), c, max_size=3),
                    max_leaves=8)


def _decodes_or_serde_error(data: bytes, typename: str) -> None:
    with contextlib.suppress(SerdeError):
        deserialize(data, typename)


@FUZZ
@given(typename=st.sampled_from(TYPES), data=st.binary(max_size=256))
def test_random_bytes_decode_or_raise_serde_error(typename: str, data: bytes) -> None:
    _decodes_or_serde_error(data, typename)


@FUZZ
@given(typename=st.sampled_from(TYPES), edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)),
                                                      min_size=1, max_size=4),
       cut=st.integers(0, 10**6) | st.none())
def test_mutated_cdr_decodes_or_raises_serde_error(typename: str, edits: list[tuple[int, int]],
                                                   cut: int | None) -> None:
    data = bytearray(VALID[typename])
    for pos, value in edits:
        data[pos % len(data)] = value
    _decodes_or_serde_error(bytes(data[: None if cut is None else cut % (len(data) + 1)]), typename)


def _configs() -> list[type]:
    return [spec.load()[1] for spec in GRAPH]


@FUZZ
@given(config_cls=st.sampled_from(_configs()), data=st.data())
def test_random_parameters_give_a_valid_config_or_one_config_error(config_cls: type, data: Any) -> None:
    names = [f.name for f in dataclasses.fields(config_cls)] or ["no_such_parameter"]
    values = data.draw(st.dictionaries(st.sampled_from(names), JSON | st.floats() | st.lists(st.floats(), max_size=4),
                                       max_size=3))
    try:
        config = config_from_mapping(config_cls, values, where="fuzz")
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, float):
            assert math.isfinite(value), f.name


@FUZZ
@given(path=st.lists(st.sampled_from(["antennas", "bursts", 0, "id", "position_body_m", "samples",
                                      "sample_rate_hz", "encoding", "bits_per_sample", "start_ns", 1]),
                     min_size=1, max_size=3),
       value=JSON)
def test_mutated_sidecar_is_accepted_or_refused_in_one_line(path: list[Any], value: Any) -> None:
    side: Any = json.loads(json.dumps(SIDECAR))
    node = side
    for key in path[:-1]:
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            return
    try:
        node[path[-1]] = value
    except (IndexError, TypeError):
        return
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "rawif.json"
        file.write_text(json.dumps(side))
        try:
            loaded = _load_sidecar(file)
            plans = _sidecar_bursts(loaded, file)
        except RawIfError as exc:
            assert "\n" not in str(exc)
            return
    assert all(isinstance(p.samples, int) for p in plans)


@FUZZ
@given(rows=st.lists(st.lists(st.text(alphabet="0123456789.-e,# x", max_size=12), min_size=1, max_size=4),
                     max_size=5))
def test_burst_times_csv_is_accepted_or_refused_in_one_line(rows: list[list[str]]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "times.csv"
        file.write_text("\n".join(",".join(r) for r in rows))
        try:
            _csv_bursts(file, 10**18, 5.714e6, 0.0228)
        except ValueError as exc:  # RawIfError is a ValueError
            assert "\n" not in str(exc)
