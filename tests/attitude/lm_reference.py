"""The stored reference of the LM core test (test_lm_core.py): inputs and outputs of the GPS
batch (``solve_batch``) and of the mag/HCI batch (``solve_mag_hci``), computed by the code of
before the one LM core (main at 8f26239: ``batch._run_lm``, ``mag_hci._lm``) and kept as
``tests/data/reference/lm_core_reference.npz``.

The cases: every batch of a realistic 60 s flight as ``spin-att process --stages
attitude,mag_hci`` hands them to the estimators (the calls recorded, with the state of each
batch's random generator), plus synthetic GPS batches whose settings drive the LM through
rejected starts, growing damping, several restart chunks and no convergence. Made with::

    python tests/attitude/lm_reference.py BAG PARAMS tests/data/reference/lm_core_reference.npz

(BAG = a processed flight with /gnss/diff_phase, /mag/field, /hci/crossings, /nav/receiver_state;
PARAMS = its parameter file), on the code of before the change.
"""
from __future__ import annotations

import dataclasses
import importlib
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

SYNTHETIC_SETTINGS: tuple[dict[str, Any], ...] = (
    {"screen_starts": 64, "chunk": 4, "max_restarts": 12},
    {"screen_starts": 32, "chunk": 2, "max_restarts": 6, "start_reject_norm": 0.3},
    {"screen_starts": 128, "chunk": 8, "max_restarts": 16, "max_iterations": 3, "gamma_initial_rel": 1e-1},
)
"""Settings of the synthetic batches (seeds 0, 1, 2; the last one with 5x the sigma it claims)."""


def flatten(obj: Any, prefix: str, out: dict[str, np.ndarray]) -> None:
    """``obj`` (dataclasses of arrays, numbers, strings, None) as named arrays."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out[f"{prefix}.__class__"] = np.array(f"{type(obj).__module__}:{type(obj).__qualname__}")
        for f in dataclasses.fields(obj):
            flatten(getattr(obj, f.name), f"{prefix}.{f.name}", out)
    elif obj is None:
        out[f"{prefix}.__none__"] = np.array(0)
    else:
        out[prefix] = np.asarray(obj)


def unflatten(store: Any, prefix: str) -> Any:
    """Inverse of :func:`flatten`."""
    if f"{prefix}.__none__" in store:
        return None
    if f"{prefix}.__class__" not in store:
        value = store[prefix]
        return value.item() if value.ndim == 0 else value
    module, name = str(store[f"{prefix}.__class__"]).split(":")
    cls = getattr(importlib.import_module(module), name)
    return cls(**{f.name: unflatten(store, f"{prefix}.{f.name}") for f in dataclasses.fields(cls)})


def synthetic_batches() -> list[tuple[Any, Any, int]]:
    """(BatchData, EstimatorSettings, seed) of the synthetic cases."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from synthetic import INERTIA, SPIN_PERIOD_S, make_batch, true_state

    from spin_att_nodes.attitude.batch import EstimatorSettings

    cases = []
    for seed, extra in enumerate(SYNTHETIC_SETTINGS):
        rng = np.random.default_rng(100 + seed)
        q0, w0 = true_state(rng)
        data, _ = make_batch(rng, q0, w0, sigma_m=0.003 * (5.0 if seed == 2 else 1.0))
        if seed == 2:
            data = dataclasses.replace(data, sigma_m=data.sigma_m / 5.0)
        cases.append((data, EstimatorSettings(inertia_kg_m2=INERTIA, spin_period_s=SPIN_PERIOD_S, **extra), seed))
    return cases


def main(bag: str, params: str, out_path: str) -> None:
    import copy

    from spin_att_nodes.attitude import batch, mag_hci
    from spin_att_nodes.pipeline import attitude as pipe_attitude
    from spin_att_nodes.pipeline import mag_hci as pipe_mag_hci
    from spin_att_nodes.pipeline.process import run_process
    from spin_att_nodes.pipeline.registry import stages_from_file

    out: dict[str, np.ndarray] = {}
    counts = {"batch": 0, "mag_hci": 0}

    def store(kind: str, inputs: dict[str, Any], state: dict[str, Any], result: Any) -> None:
        key = f"{kind}{counts[kind]}"
        counts[kind] += 1
        for name, value in inputs.items():
            flatten(value, f"{key}.in.{name}", out)
        out[f"{key}.rng"] = np.array(json.dumps(state))
        flatten(result, f"{key}.out", out)

    solve_batch, solve_mag_hci = batch.solve_batch, mag_hci.solve_mag_hci

    def recording_batch(data: Any, settings: Any, rng: np.random.Generator, extra_starts: Any = (), extra_models: Any = ()) -> Any:
        assert not extra_starts and not extra_models
        state = copy.deepcopy(rng.bit_generator.state)
        result = solve_batch(data, settings, rng)
        store("batch", {"data": data, "settings": settings}, state, result)
        return result

    def recording_mag_hci(mag: Any, hci: Any, settings: Any, rng: np.random.Generator) -> Any:
        state = copy.deepcopy(rng.bit_generator.state)
        result = solve_mag_hci(mag, hci, settings, rng)
        store("mag_hci", {"mag": mag, "hci": hci, "settings": settings}, state, result)
        return result

    pipe_attitude.solve_batch = recording_batch  # type: ignore[assignment]
    pipe_mag_hci.mag_hci.solve_mag_hci = recording_mag_hci  # type: ignore[assignment]
    scratch = Path(out_path).with_suffix(".bag.tmp")
    run_process(Path(bag), scratch, stages_from_file(Path(params), ["attitude", "mag_hci"]))
    for data, settings, seed in synthetic_batches():
        rng = np.random.default_rng(seed)
        recording_batch(data, settings, rng)
    shutil.rmtree(scratch)
    np.savez_compressed(out_path, **out)
    print(counts, "->", out_path)


if __name__ == "__main__":
    main(*sys.argv[1:4])
