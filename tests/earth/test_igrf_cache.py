"""The IGRF coefficient cache (earth/magfield.py): one read of the coefficient file per process,
and the same field, bit for bit, as ppigrf reading its file on every call."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.earth import magfield

R_ECEF_M = np.array([[-2.31e6, -1.42e6, 5.93e6], [-2.25e6, -1.50e6, 6.08e6]])
T_GPS_S = 1_325_030_400.0


def test_cached_field_equals_ppigrf_reading_its_file_every_call(monkeypatch: pytest.MonkeyPatch) -> None:
    cached = [magfield.field_ecef_t(R_ECEF_M, T_GPS_S + dt) for dt in (0.0, 6.0, 60.0)]
    import ppigrf.ppigrf as impl

    reader = impl.read_shc
    assert reader.cache_info().misses == 1 and reader.cache_info().hits >= 2  # type: ignore[attr-defined]
    monkeypatch.setattr(impl, "read_shc", reader.__wrapped__)  # type: ignore[attr-defined]
    fresh = [magfield.field_ecef_t(R_ECEF_M, T_GPS_S + dt) for dt in (0.0, 6.0, 60.0)]
    for a, b in zip(cached, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(cached[0], cached[2])  # the date does reach the coefficients
