"""``spin-att error-budget``: its worlds and its arithmetic (the runs themselves are long: not here)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from spin_att_nodes.budget import combine, markdown, worlds
from spin_att_nodes.sim.scenario import load_scenario
from spin_att_nodes.sim.world import draw_world


def test_worlds_switch_each_source_off_in_turn() -> None:
    sc = load_scenario()
    w = worlds(sc)
    names = sc.errors.names()
    assert list(w) == ["all on", *[f"no {n}" for n in names], "no knowledge", "all off"]
    for n in names:
        off = w[f"no {n}"].errors
        assert not getattr(off, n).enabled and all(getattr(off, m).enabled for m in names if m != n)
    assert not any(getattr(w["all off"].errors, n).enabled for n in names)
    nominal = draw_world(w["all off"])
    np.testing.assert_array_equal(nominal.inertia_kg_m2, sc.rigid_body.principal_inertia_kg_m2)
    assert nominal.spin_rate_hz == sc.rigid_body.spin_rate_hz
    assert w["no knowledge"].errors == sc.errors
    assert not np.array_equal(draw_world(w["all on"]).inertia_kg_m2, nominal.inertia_kg_m2)


def test_combine_weights_each_run_by_its_batches() -> None:
    runs = [{"solutions": {"gps": {"attitude_rms_deg": 0.3, "rate_rms_deg_s": 0.1, "nees_mean": 1.0, "converged": 3,
                                   "total": 4, "confidently_wrong": 1}}},
            {"solutions": {"gps": {"attitude_rms_deg": 0.6, "rate_rms_deg_s": 0.2, "nees_mean": 2.0, "converged": 1,
                                   "total": 1, "confidently_wrong": 0}}}]
    c = combine(runs)["gps"]
    assert c["attitude_rms_deg"] == pytest.approx(math.sqrt((3 * 0.09 + 0.36) / 4))
    assert c["rate_rms_deg_s"] == pytest.approx(math.sqrt((3 * 0.01 + 0.04) / 4))
    assert c["nees_mean"] == pytest.approx(1.25)
    assert (c["converged"], c["total"], c["confidently_wrong"]) == (4, 5, 1)
    table = markdown({"worlds": {"all on": {"gps": c}}})
    assert "| all on | 0.397 / 0.132 / 1.25 / 4/5 (1) | - | - |" in table
