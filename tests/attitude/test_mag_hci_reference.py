"""The mag/HCI batch (issue 14's compiled rows) against the solutions of main at a520820, the
numpy models it replaced, stored in ``tests/data/mag_hci/solutions_a520820.json``.

Four noisy synthetic batches (noise, bias and timing jitter drawn from fixed seeds; two with a
spurious pulse, so the outlier loop runs) with the default flight's consider terms are solved as
``solve_mag_hci`` does on the default flight. The rows are the same arithmetic in another order
(``A(q) = A(p) A(q0)``, scalar loops instead of numpy's), so the solutions agree to rounding:
1e-12 in q0 and omega0, 1e-9 relative in the covariance and cost (the LM stops at a decrease
of 1e-6 of the cost, and a rounding change can move a start's stop by one iteration, whose step is
that small). Regenerate (only for a deliberate change of the estimator) with
``PYTHONPATH=<a520820>/src/spin_att_nodes:. python -m tests.attitude.test_mag_hci_reference`` (in the
repository root; ``<a520820>``: ``git archive a520820 src`` unpacked).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from spin_att_nodes.attitude import mag_hci as mh

from .test_mag_hci import BORESIGHT, HORIZON_M, R_ECI_M, SETTINGS, _models, _truth

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "mag_hci" / "solutions_a520820.json"
CONSIDER = mh.ConsiderSigmas(  # the shipped params.yaml's knowledge terms, in rad
    inertia_fraction=0.03, principal_axis_rad=np.radians(0.3), field_model_t=3.5e-7, mag_scale=0.005,
    mag_nonorthogonality_rad=np.radians(0.1), mag_misalignment_rad=np.radians(0.3), mag_soft_iron=0.005,
    mag_time_tag_s=0.003, hci_boresight_rad=np.radians(0.3), hci_horizon_altitude_m=3000.0,
    hci_horizon_variation_m=3536.0, hci_timing_bias_s=0.002,
)


def _batch(seed: int, spurious: bool) -> tuple[mh.MagModel, mh.HciModel]:
    body, _, _ = _truth(seed)
    rng = np.random.default_rng(100 + seed)
    mag, hci = _models(body, 1e-7 * rng.standard_normal(3))
    mag = mh.MagModel(mag.t_rel_s, mag.field_body_t + 7e-8 * rng.standard_normal(mag.field_body_t.shape),
                      mag.field_eci_t, np.full(mag.t_rel_s.size, 7e-8), 2e-7)
    t = hci.t_rel_s + 1e-3 * rng.standard_normal(hci.t_rel_s.size)
    bore, pos, edge = hci.boresight_body, hci.position_eci_m, hci.edge
    if spurious:
        t = np.append(t, 0.5 * (t[0] + t[1]))
        bore = np.vstack([bore, BORESIGHT / np.linalg.norm(BORESIGHT)])
        pos, edge = np.vstack([pos, R_ECI_M]), np.append(edge, 0)
    order = np.argsort(t)
    return mag, mh.HciModel(t[order], bore[order], pos[order], edge[order], np.full(t.size, 1e-3), HORIZON_M)


def _solutions() -> list[dict[str, Any]]:
    settings = mh.MagHciSettings(SETTINGS.inertia_kg_m2, SETTINGS.spin_period_s, max_step_s=SETTINGS.max_step_s,
                                 consider=CONSIDER)
    out = []
    for seed, spurious in ((1, False), (1, True), (4, True), (3, False)):
        sol = mh.solve_mag_hci(*_batch(seed, spurious), settings, np.random.default_rng([0, seed]))
        out.append({"q0": sol.q0.tolist(), "omega0_rad_s": sol.omega0_rad_s.tolist(),
                    "covariance": sol.covariance.tolist(), "mag_bias_body_t": sol.mag_bias_body_t.tolist(),
                    "cost": sol.cost, "converged": sol.converged, "crossings_used": sol.crossings_used,
                    "crossings_rejected": sol.crossings_rejected, "restarts": sol.restarts})
    return out


def test_solutions_equal_main_a520820_to_rounding() -> None:
    stored = json.loads(REFERENCE.read_text())
    assert [s["crossings_rejected"] for s in stored] == [0, 1, 1, 0] and all(s["converged"] for s in stored)
    for new, ref in zip(_solutions(), stored, strict=True):
        for key in ("converged", "crossings_used", "crossings_rejected", "restarts"):
            assert new[key] == ref[key], key
        np.testing.assert_allclose(new["q0"], ref["q0"], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(new["omega0_rad_s"], ref["omega0_rad_s"], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(new["mag_bias_body_t"], ref["mag_bias_body_t"], rtol=0.0, atol=1e-16)
        np.testing.assert_allclose(new["cost"], ref["cost"], rtol=1e-9)
        cov, cov_ref = np.array(new["covariance"]), np.array(ref["covariance"])
        np.testing.assert_allclose(cov, cov_ref, rtol=0.0, atol=1e-9 * np.abs(np.diag(cov_ref)).max())


if __name__ == "__main__":
    REFERENCE.write_text(json.dumps(_solutions(), indent=1) + "\n")
