"""The stored reference of test_kernels.py: what the numpy code of before the compiled kernels
(main at a520820: ``models.fix_arc_integers``, ``lambda_.ltdl`` / ``reduce`` / ``search`` /
``solve``) computes on fixed inputs, kept as ``tests/data/reference/batch_kernels_reference.npz``.

The inputs (:func:`cases`) are seeded: integer fixes of residuals with one sample per arc (as the
attitude stage hands them over) and with several, and float ambiguities with covariances of the
batch's structure (diagonal plus rank one, ~130 arcs) and dense random ones. Made with::

    PYTHONPATH=OLD_CHECKOUT/src/spin_att_nodes python tests/attitude/kernel_reference.py \\
        tests/data/reference/batch_kernels_reference.npz

(OLD_CHECKOUT: the tree of the code of before, e.g. ``git archive a520820 | tar -x -C DIR``).
"""
from __future__ import annotations

import sys
from typing import Any

import numpy as np

LAMBDA_M = 0.19029367279836487
"""GPS L1 wavelength, m."""


def fix_cases() -> list[dict[str, Any]]:
    """Inputs of ``fix_arc_integers``: residuals (K, M), weights, arcs, reference arc."""
    rng = np.random.default_rng(20261217)
    out = []
    for n_arcs, per_arc, k in ((131, 1, 64), (12, 1, 7), (9, 4, 33), (40, 3, 16), (300, 1, 5)):
        arc = np.repeat(np.arange(n_arcs), per_arc)
        rng.shuffle(arc)
        sigma = rng.uniform(0.002, 0.008, arc.size)
        scale = rng.choice([0.003, 0.05, 2.0])
        residual = scale * rng.standard_normal((k, arc.size)) + LAMBDA_M * rng.integers(-40, 40, (k, n_arcs))[:, arc]
        out.append({"residual_m": residual, "weight_m2": 1.0 / sigma**2, "arc_index": arc.astype(np.int64),
                    "n_arcs": n_arcs, "reference_arc": int(rng.integers(n_arcs))})
    return out


def lambda_cases() -> list[dict[str, Any]]:
    """Inputs of ``lambda_.solve``: float ambiguities and covariances."""
    rng = np.random.default_rng(1217)
    out = []
    for n in (131, 60, 8):  # the batch's structure: (diag(1 / W_p) + 1 / W_ref) / lambda^2
        w = 1.0 / rng.uniform(0.003, 0.006, n + 1) ** 2
        q = (np.diag(1.0 / w[1:]) + 1.0 / w[0]) / LAMBDA_M**2
        a_hat = rng.integers(-50, 50, n) + rng.multivariate_normal(np.zeros(n), 2.0 * q)  # ~1.4 sigma off
        out.append({"a_hat": a_hat, "q": q})
    for n in (2, 5, 12, 25):  # dense, strongly correlated
        g = rng.standard_normal((n, n))
        q = 0.05 * (g @ g.T / n + 0.02 * np.eye(n))
        out.append({"a_hat": rng.normal(0.0, 5.0, n) * np.sqrt(np.diag(q)), "q": q})
    return out


def compute() -> dict[str, np.ndarray]:
    """Every case's inputs and outputs under the code on ``sys.path``."""
    from spin_att_nodes.attitude import lambda_, models

    store: dict[str, np.ndarray] = {}
    for i, case in enumerate(fix_cases()):
        fix = models.fix_arc_integers(case["residual_m"], case["weight_m2"], case["arc_index"], case["n_arcs"],
                                      case["reference_arc"], LAMBDA_M)
        for name, value in {**case, "delta_rho0_m": fix.delta_rho0_m, "integers": fix.integers,
                            "residual_out_m": fix.residual_m, "cost": fix.cost}.items():
            store[f"fix{i}.{name}"] = np.asarray(value)
    for i, case in enumerate(lambda_cases()):
        low, d = lambda_.ltdl(case["q"])
        low_r, d_r = low.copy(), d.copy()
        z = lambda_.reduce(low_r, d_r)
        cand, sq = lambda_.search(low_r, d_r, z.T @ (case["a_hat"] - np.floor(case["a_hat"] + 0.5)), m=3)
        res = lambda_.solve(case["a_hat"], case["q"])
        for name, value in {**case, "low": low, "d": d, "z": z, "low_reduced": low_r, "d_reduced": d_r, "cand": cand,
                            "sq": sq, "best": res.best, "second": res.second, "ratio": res.ratio,
                            "success_rate": res.success_rate}.items():
            store[f"lambda{i}.{name}"] = np.asarray(value)
    return store


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **compute())
    print("->", sys.argv[1])
