"""Damaged MCAP files: truncation at many offsets, seeded byte flips in the head, middle and tail.

For each damaged copy of a CRC-carrying bag (the first 3 s of mica_small, written by BagWriter):

* reading it (``BagReader``, what every command uses) either fails with a ``BagError`` or yields
  exactly the original messages: never fewer, never other bytes (that would be a silent loss);
* ``spin-att info --check`` (``check_bag``) reports at least one problem: every flip is found;
* ``spin-att recover`` (``recover_bag``) never crashes: a clean ``BagError``, or a valid bag of
  original messages only, with every part it left out reported.
"""
from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest
from faultlib import SCALE, Faults

from spin_att_nodes.io.bag import BagError, BagReader, check_bag, recover_bag

TRUNCATIONS = 30 * SCALE
FLIPS_PER_REGION = 15 * SCALE
REGIONS = ("head", "middle", "tail")


def _damaged(crc_bag: Path, tmp_path: Path, data: bytes) -> Path:
    bag = tmp_path / "damaged"
    shutil.copytree(crc_bag, bag)
    (bag / f"{crc_bag.name}.mcap").rename(bag / "damaged.mcap")
    meta = (bag / "metadata.yaml").read_text().replace(f"{crc_bag.name}.mcap", "damaged.mcap")
    (bag / "metadata.yaml").write_text(meta)
    (bag / "damaged.mcap").write_bytes(data)
    return bag


def _judge(bag: Path, tmp_path: Path, original: list[tuple[str, int, bytes]], faults: Faults) -> None:
    """The three promises above, for one damaged bag."""
    try:
        with BagReader(bag) as reader:
            got = [(t, n, d) for t, _, n, d in reader.raw_messages()]
    except BagError as exc:
        faults.clear_error(str(exc))
        assert str(bag) in str(exc)
    else:
        if sorted(got) != sorted(original):
            faults.fail("silent loss", f"read {len(got)} of {len(original)} messages (or other bytes) without an error")
        faults.complete()
    problems, _ = check_bag(bag)
    if faults.outcome == "clear error" and not problems:
        faults.fail("silent loss", "info --check found nothing in a bag that cannot be read")
    out = tmp_path / "recovered"
    try:
        counts, notes = recover_bag(bag, out)
    except BagError as exc:
        assert "\n" not in str(exc) and not out.exists()
        return
    with BagReader(out) as reader:  # recover's output is finalized and reads back whole
        kept = [(t, n, d) for t, _, n, d in reader.raw_messages()]
    assert sum(counts.values()) == len(kept)
    assert set(kept) <= set(original), "recover wrote a message that was not in the input"
    if len(kept) < len(original):
        assert notes, "recover left messages out without saying so"
    assert not check_bag(out)[0]


@pytest.mark.parametrize("k", range(TRUNCATIONS))
def test_truncated(k: int, crc_bag: Path, crc_messages: list[tuple[str, int, bytes]], tmp_path: Path,
                   faults: Faults) -> None:
    data = (crc_bag / f"{crc_bag.name}.mcap").read_bytes()
    # offsets spread over the whole file, plus the first bytes and the last bytes (footer, magic)
    special = [0, 1, 7, 8, 20, len(data) - 1, len(data) - 8, len(data) - 9, len(data) - 30]
    cut = special[k] if k < len(special) else random.Random(k).randrange(1, len(data))
    bag = _damaged(crc_bag, tmp_path, data[:cut])
    assert check_bag(bag)[0], "info --check did not report a truncation"
    _judge(bag, tmp_path, crc_messages, faults)


@pytest.mark.parametrize("region", REGIONS)
@pytest.mark.parametrize("seed", range(FLIPS_PER_REGION))
def test_byte_flip(region: str, seed: int, crc_bag: Path, crc_messages: list[tuple[str, int, bytes]],
                   tmp_path: Path, faults: Faults) -> None:
    data = bytearray((crc_bag / f"{crc_bag.name}.mcap").read_bytes())
    rng = random.Random(f"{region}-{seed}")
    third = len(data) // 3
    lo = {"head": 0, "middle": third, "tail": 2 * third}[region]
    hi = len(data) if region == "tail" else lo + third
    for _ in range(rng.choice((1, 1, 2, 4))):
        data[rng.randrange(lo, hi)] ^= 1 << rng.randrange(8)
    bag = _damaged(crc_bag, tmp_path, bytes(data))
    problems, _ = check_bag(bag)
    assert problems, "info --check missed a byte flip"
    _judge(bag, tmp_path, crc_messages, faults)
