"""The estimators' parameters from what a scenario's flight team knows (never from its truth).

:func:`estimator_params` maps the scenario's nominal values and ``knowledge`` 1-sigmas onto the
parameter names of the nodes; :func:`write_params_file` writes the shipped parameter file with
those values in place (``spin-att simulate --params-out``). The shipped ``config/params.yaml``
holds the values of ``mica_realistic`` (a test checks it), so an ideal-world bag is processed
with ``write_params_file(load_scenario("mica_ideal"), ...)``.

Derived terms: the baseline's 1-sigma per component is
``sqrt(2 (antenna_position_sigma^2 + pco_horizontal_sigma^2))`` (two antennas, each surveyed and
with its own horizontal phase-centre offset); the horizon's variation with the tangent point,
``A cos(az - az_0)`` of unknown phase ``az_0``, is ``a cos(az) + b sin(az)`` with ``a`` and ``b``
each of 1-sigma ``A / sqrt(2)`` (``hci_horizon_variation_sigma_m``), on top of the flight's mean
(``hci_horizon_sigma_m`` = ``knowledge.hci_horizon_altitude_sigma_m``).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from spin_att_nodes.constants import F_L1_HZ
from spin_att_nodes.io import yaml_safe
from spin_att_nodes.pipeline.registry import default_params_file
from spin_att_nodes.sim.scenario import Scenario


def estimator_params(sc: Scenario) -> dict[str, dict[str, Any]]:
    """``{node: {parameter: value}}`` of every parameter the scenario's knowledge decides."""
    kn, er = sc.knowledge, sc.errors
    pos = np.asarray(sc.antennas.positions_body_m, dtype=float)
    inertia = [float(x) for x in sc.rigid_body.principal_inertia_kg_m2]
    spin_period_s = 1.0 / sc.rigid_body.spin_rate_hz
    pco_h = er.phase_centre.pco_horizontal_sigma_m if er.phase_centre.enabled else 0.0
    variation = er.hci.horizon_variation_m if er.hci.enabled else 0.0
    sensors = {
        "mag_noise_sigma_t": sc.magnetometer.noise_sigma_t,
        "mag_bias_sigma_t": sc.magnetometer.bias_sigma_t,
        "hci_horizon_altitude_m": sc.hci.horizon_altitude_m,
        "field_model_sigma_t": kn.field_model_sigma_t,
        "mag_scale_sigma": kn.mag_scale_sigma,
        "mag_nonorthogonality_sigma_deg": kn.mag_nonorthogonality_sigma_deg,
        "mag_misalignment_sigma_deg": kn.mag_misalignment_sigma_deg,
        "mag_soft_iron_sigma": kn.mag_soft_iron_sigma,
        "mag_time_tag_sigma_s": kn.mag_time_tag_sigma_s,
        "hci_boresight_sigma_deg": kn.hci_boresight_sigma_deg,
        "hci_horizon_sigma_m": kn.hci_horizon_altitude_sigma_m,
        "hci_horizon_variation_sigma_m": variation / math.sqrt(2.0),
        "hci_timing_bias_sigma_s": kn.hci_timing_bias_sigma_s,
    }
    dynamics = {
        "inertia_kg_m2": inertia,
        "spin_period_s": spin_period_s,
        "inertia_sigma_fraction": kn.inertia_sigma_fraction,
        "principal_axis_sigma_deg": kn.principal_axis_misalignment_sigma_deg,
    }
    phases = {
        "phase_model_sigma_m": kn.phase_pattern_sigma_m,
        "baseline_sigma_m": math.sqrt(2.0 * (kn.antenna_position_sigma_m**2 + pco_h**2)),
    }
    return {
        "tracker": {
            "clock_phase_psd_cycles2_s": sc.receiver_clock.bias_noise_psd_s2_s * F_L1_HZ**2,
            "clock_freq_psd_hz2_s": sc.receiver_clock.drift_noise_psd_s2_s3 * F_L1_HZ**2,
        },
        "diff_phase": {"baseline_body_m": [float(x) for x in pos[0] - pos[1]]},
        "attitude": {**dynamics, **phases},
        "mag_hci": {**dynamics, **sensors},
        "attitude_joint": {**dynamics, **phases, **sensors},
        "attitude_smoother": {
            "inertia_kg_m2": inertia,
            "inertia_sigma_fraction": kn.inertia_sigma_fraction,
            "principal_axis_sigma_deg": kn.principal_axis_misalignment_sigma_deg,
            "dissipation_coefficient_kg_m2_s": (sc.rigid_body.dissipation_coefficient_kg_m2_s
                                                if sc.rigid_body.dissipation_enabled else 0.0),
            "pattern_sigma_m": kn.phase_pattern_sigma_m,
            "phase_model_sigma_m": kn.phase_pattern_sigma_m,
            "baseline_sigma_m": phases["baseline_sigma_m"],
        },
    }


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's parameter-file parser rejects YAML aliases: write every value out."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_params_file(sc: Scenario, out: str | Path, base: str | Path | None = None) -> Path:
    """``base`` (ROS layout; default: the shipped file) with :func:`estimator_params` of ``sc`` in
    place, written to ``out``."""
    base = base if base is not None else default_params_file()
    data = yaml_safe.safe_load(Path(base).read_text()) if base is not None else {}
    for node, values in estimator_params(sc).items():
        data.setdefault(node, {}).setdefault("ros__parameters", {}).update(values)
    out = Path(out)
    out.write_text(f"# estimator parameters from the knowledge of scenario {sc.name} (spin_att_nodes.sim.params)\n"
                   + yaml.dump(data, Dumper=_NoAliasDumper, sort_keys=False))
    return out
