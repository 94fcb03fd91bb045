"""Raw IF sample files (no header) <-> int8 sample arrays as carried by ``spin_att_msgs/RfBurst``.

Encodings (``ENCODINGS``; README.md "Raw IF formats"), with the GNSS-SDR File_Signal_Source
``item_type`` that reads the same layout:

* ``real-int8`` (``byte``, read/write): one int8 per real sample; arrays of shape (n,).
* ``complex-int8`` (``ibyte``, read/write): int8 I, Q per sample, I + jQ; arrays (n, 2).
* ``complex-int8-iq-conj`` (read only): int8 I, Q forming I - jQ (PocketSDR); Q is negated on
  read so the arrays are I + jQ.
* ``complex-float32`` (``gr_complex``, read only): float32 I, Q, quantised to int8; arrays (n, 2).

Arrays always follow the project's convention: complex samples are I + jQ with the signal
``a d c exp(+j 2 pi (f_IF t + phi))`` (docs/architecture.md), so a file using I - jQ must be read
with ``complex-int8-iq-conj`` or every Doppler changes sign. Float samples are quantised per
read (per burst) with ``scale = FLOAT_TARGET_RMS / rms`` (rounded to nearest, clipped to
+-127), which keeps about 4 sigma of head-room and is deterministic.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FLOAT_TARGET_RMS = 30.0
"""RMS (per component) that float input is scaled to before rounding to int8."""


class RawIfError(ValueError):
    """A raw IF file does not fit its declared encoding, or an unknown encoding was asked for."""


@dataclass(frozen=True)
class RawEncoding:
    """How one sample is stored in a raw file."""

    name: str
    item_type: str
    """GNSS-SDR File_Signal_Source ``item_type`` that reads this layout ("" if none)."""
    is_complex: bool
    dtype: str
    """numpy dtype of one stored component."""
    writable: bool
    conjugate: bool = False
    """Stored as I - jQ: Q is negated on read."""

    @property
    def bytes_per_sample(self) -> int:
        return np.dtype(self.dtype).itemsize * (2 if self.is_complex else 1)


ENCODINGS: dict[str, RawEncoding] = {
    e.name: e
    for e in (
        RawEncoding("real-int8", "byte", False, "i1", True),
        RawEncoding("complex-int8", "ibyte", True, "i1", True),
        RawEncoding("complex-int8-iq-conj", "", True, "i1", False, conjugate=True),
        RawEncoding("complex-float32", "gr_complex", True, "<f4", False),
    )
}
"""Supported raw encodings by name."""


def encoding(name: str) -> RawEncoding:
    """Look up an encoding by name.

    Raises:
        RawIfError: unknown name (the message lists the known ones).
    """
    try:
        return ENCODINGS[name]
    except KeyError:
        raise RawIfError(f"encoding: unknown raw IF encoding {name!r} (known: {', '.join(ENCODINGS)})") from None


def samples_in_file(path: str | Path, encoding_name: str) -> int:
    """Number of (real or complex) samples in ``path``.

    Raises:
        RawIfError: the file size is not a whole number of samples, or the file is empty.
        OSError: the file cannot be read.
    """
    enc = encoding(encoding_name)
    size = Path(path).stat().st_size
    if size == 0 or size % enc.bytes_per_sample:
        raise RawIfError(
            f"{path}: {size} bytes is not a whole number of {enc.name} samples "
            f"({enc.bytes_per_sample} bytes each)"
        )
    return size // enc.bytes_per_sample


def quantise_float(components: NDArray[np.floating]) -> NDArray[np.int8]:
    """Float samples to int8: scale to ``FLOAT_TARGET_RMS`` RMS, round, clip to [-127, 127]."""
    x = np.asarray(components, dtype=np.float64)
    rms = float(np.sqrt(np.mean(x * x))) if x.size else 0.0
    scale = FLOAT_TARGET_RMS / rms if rms > 0.0 else 1.0
    return np.clip(np.rint(x * scale), -127, 127).astype(np.int8)


def read_raw(
    path: str | Path, encoding_name: str, offset_samples: int = 0, count: int | None = None
) -> NDArray[np.int8]:
    """Read ``count`` samples (all if None) starting at sample ``offset_samples``.

    Returns:
        int8 array: shape (n,) for real encodings, (n, 2) holding I, Q (I + jQ) for complex ones.

    Raises:
        RawIfError: size mismatch (see :func:`samples_in_file`) or a range beyond the file end.
    """
    enc = encoding(encoding_name)
    total = samples_in_file(path, encoding_name)
    n = total - offset_samples if count is None else count
    if offset_samples < 0 or n < 0 or offset_samples + n > total:
        raise RawIfError(f"{path}: samples {offset_samples}..{offset_samples + n} beyond the {total} in the file")
    per = 2 if enc.is_complex else 1
    comp = np.fromfile(path, dtype=enc.dtype, count=n * per, offset=offset_samples * enc.bytes_per_sample)
    if enc.dtype != "i1":
        comp = quantise_float(comp)
    out = comp.astype(np.int8, copy=False).reshape((n, 2) if enc.is_complex else (n,))
    if enc.conjugate:
        # Negate Q; -(-128) does not fit int8, so it saturates to +127.
        out = out.copy()
        out[:, 1] = np.clip(-out[:, 1].astype(np.int16), -128, 127).astype(np.int8)
    return out


def write_raw(path: str | Path, samples: NDArray[np.int8], encoding_name: str, append: bool = False) -> None:
    """Write int8 samples ((n,) real or (n, 2) I, Q) in a writable encoding.

    Raises:
        RawIfError: the encoding is read-only or does not match the array's shape.
    """
    enc = encoding(encoding_name)
    if not enc.writable:
        raise RawIfError(f"encoding: {enc.name} can be read but not written")
    arr = np.asarray(samples)
    expected = 2 if enc.is_complex else 1
    if arr.dtype != np.int8 or (arr.ndim == 2 and arr.shape[1] != 2) or arr.ndim != expected:
        raise RawIfError(f"samples: {enc.name} needs int8 of shape {'(n, 2)' if enc.is_complex else '(n,)'}, "
                         f"got {arr.dtype} {arr.shape}")
    with open(path, "ab" if append else "wb") as fh:
        fh.write(np.ascontiguousarray(arr).tobytes())


def infer_bits_per_sample(samples: NDArray[np.int8]) -> int:
    """Quantiser bits per component: b if all values are odd with |v| <= 2^b - 1 (b <= 4), else 8.

    Two-bit MAX2771 data ({-3, -1, 1, 3}) gives 2, peregrine's 3-bit data gives 3.
    """
    if samples.size == 0:
        return 8
    v = np.asarray(samples, dtype=np.int16)
    if np.all(v & 1):
        peak = int(np.max(np.abs(v)))
        for bits in range(1, 5):
            if peak <= 2**bits - 1:
                return bits
    return 8
