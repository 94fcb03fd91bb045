"""The kernels built ahead of time (spin_att_nodes/aot.py): which calls they take, when a build is
used, and that a run on them is the JIT's bit for bit without importing numba."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes import aot

SMALL_BAG = Path(__file__).resolve().parents[1] / "bags" / "mica_small"
EXPORT = aot.Export("spin_att_nodes.gnss.kernels", "copy_vector", "f8[1] i8 f4[2,ro] c16[3,A] b1")


@pytest.fixture(autouse=True)
def _fresh_entries() -> Iterator[None]:
    aot.entry.cache_clear()
    yield
    aot.entry.cache_clear()


def _checked(monkeypatch: pytest.MonkeyPatch) -> tuple[Any, list[str]]:
    calls: list[str] = []
    monkeypatch.setattr(aot, "_jit", lambda module, name, factory=None: lambda *a: calls.append("jit"))
    return aot._Checked(lambda *a: calls.append("built"), aot._args(EXPORT), EXPORT), calls


def _good() -> list[Any]:
    ro = np.zeros((2, 3), dtype=np.float32)
    ro.setflags(write=False)
    return [np.zeros(4), 3, ro, np.zeros((4, 2, 6), dtype=np.complex128)[:, :, ::2], True]


def test_argument_words_parse_to_their_types_and_bad_words_are_refused() -> None:
    assert aot._Arg.parse("f4[2,ro]") == aot._Arg("f4", 2, "C", True)
    assert aot._Arg.parse("c16[3,A]") == aot._Arg("c16", 3, "A", False)
    assert aot._Arg.parse("i8") == aot._Arg("i8", 0, "C", False)
    for bad in ("f3[1]", "i8[1,x]", "q", "f8[1,ro,z]"):
        with pytest.raises(ValueError, match="aot:"):
            aot._Arg.parse(bad)
    assert all(aot._args(e) for e in aot.EXPORTS)  # every export's words parse


def test_a_call_with_the_exported_types_takes_the_build(monkeypatch: pytest.MonkeyPatch) -> None:
    checked, calls = _checked(monkeypatch)
    checked(*_good())
    writable_for_ro = _good()
    writable_for_ro[2] = np.zeros((2, 3), dtype=np.float32)  # a read-only argument may be writable
    checked(*writable_for_ro)
    numpy_scalars = _good()
    numpy_scalars[1], numpy_scalars[4] = np.int64(3), np.bool_(True)
    checked(*numpy_scalars)
    assert calls == ["built"] * 3


@pytest.mark.parametrize("index, value", [
    (0, np.zeros(4, dtype=np.float32)),  # another dtype
    (0, np.zeros((4, 1))),  # another ndim
    (0, np.zeros(8)[::2]),  # not C-contiguous where the export is
    (1, 3.0),  # a float for an int64
    (1, True),  # a bool for an int64 (numba types it boolean)
    (1, np.int32(3)),  # another integer type
    (2, [[0.0] * 3] * 2),  # not an array
    (4, 1),  # an int for a bool
])
def test_a_call_with_any_other_types_goes_to_the_jit(monkeypatch: pytest.MonkeyPatch, index: int, value: Any) -> None:
    checked, calls = _checked(monkeypatch)
    args = _good()
    args[index] = value
    checked(*args)
    assert calls == ["jit"]


def test_a_read_only_array_where_the_export_writes_and_a_wrong_count_go_to_the_jit(monkeypatch: pytest.MonkeyPatch) -> None:
    checked, calls = _checked(monkeypatch)
    args = _good()
    args[0].setflags(write=False)
    checked(*args)
    checked(*_good()[:-1])
    assert calls == ["jit", "jit"]


def test_build_status_says_why_a_build_is_not_used(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(aot.AOT_ENV, raising=False)
    assert aot.build_status(tmp_path).startswith("not built")
    (tmp_path / aot.STAMP_NAME).write_text(json.dumps({"digest": "0" * 64}))
    assert aot.build_status(tmp_path).startswith("stale")
    (tmp_path / aot.STAMP_NAME).write_text(json.dumps({"digest": aot._source_digest()}))
    assert aot.build_status(tmp_path).startswith("not built")  # a stamp without its extension
    (tmp_path / f"{aot.MODULE_NAME}.cpython-311-x86_64-linux-gnu.so").write_bytes(b"")
    assert aot.build_status(tmp_path) == "current"
    monkeypatch.setenv(aot.AOT_ENV, "0")
    assert aot.build_status(tmp_path).startswith("off")


def test_the_digest_follows_the_kernel_sources(monkeypatch: pytest.MonkeyPatch) -> None:
    before = aot._source_digest()
    monkeypatch.setattr(aot, "SOURCE_MODULES", aot.SOURCE_MODULES[:-1])
    assert aot._source_digest() != before


def test_without_a_current_build_every_kernel_is_the_jits(monkeypatch: pytest.MonkeyPatch) -> None:
    from spin_att_nodes.gnss import kernels as jit_kernels

    monkeypatch.setattr(aot, "_loaded", lambda: None)
    assert aot.entry("spin_att_nodes.gnss.kernels", "banks_sums") is jit_kernels.banks_sums
    assert aot.kernels("spin_att_nodes.gnss.kernels").tap_sums is jit_kernels.tap_sums  # not exported: the JIT's


def test_make_setup_built_the_kernels_where_there_is_a_c_compiler() -> None:
    """``make setup`` builds them (Makefile, ``AOT_STAMP``); a failed build would leave every
    process on the JIT without a word, so on a machine that can build them they must be there."""
    status = aot.build_status()
    if status.startswith("off") or not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip(f"no build expected here ({status})")
    assert status == "current", f"the ahead-of-time kernels are {status}"


RUN = """
import sys
from spin_att_nodes.cli import main
sys.argv = ["spin-att", "process", sys.argv[1], sys.argv[2], "--one-process"]
try:
    main()
except SystemExit as exc:
    assert not exc.code, exc.code
from spin_att_nodes import aot
print(aot.build_status(), "numba" in sys.modules)
"""


def _process(out: Path, aot_on: bool) -> str:
    env = {**os.environ, aot.AOT_ENV: "1" if aot_on else "0", "CI": "true"}
    run = subprocess.run([sys.executable, "-c", RUN, str(SMALL_BAG), str(out)], capture_output=True, text=True,
                         env=env, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout.strip().splitlines()[-1]


def _messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    from spin_att_nodes.io.bag import BagReader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with BagReader(bag) as reader:
        for topic, _, t_ns, raw in reader.raw_messages(list(reader.topics)):
            out.setdefault(topic, []).append((t_ns, bytes(raw)))
    return out


@pytest.mark.skipif(aot.build_status() != "current", reason=f"the ahead-of-time build is {aot.build_status()}")
def test_process_on_the_build_is_the_jits_bit_for_bit_and_never_imports_numba(tmp_path: Path) -> None:
    """Every output topic of ``process`` on the 10 s bag, every stage in one process, with the
    build and on the JIT: the same messages, byte for byte; with the build, no stage fell back to
    the JIT (numba never imported: every kernel call of the default flight has an export)."""
    assert _process(tmp_path / "built", aot_on=True) == "current False"
    assert _process(tmp_path / "jit", aot_on=False) == f"off ({aot.AOT_ENV}=0) True"
    built, jit = _messages(tmp_path / "built"), _messages(tmp_path / "jit")
    assert sorted(built) == sorted(jit) and len(built) > 10
    for topic in jit:
        assert built[topic] == jit[topic], topic


@pytest.mark.skipif(aot.build_status() != "current", reason=f"the ahead-of-time build is {aot.build_status()}")
def test_threads_asking_for_the_build_at_once_get_one_module(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stage's warm-up thread and the stream's can ask for the first kernel together: the
    extension is loaded once."""
    import threading

    aot._load_extension.cache_clear()
    loads: list[int] = []
    real = aot.importlib.util.module_from_spec
    monkeypatch.setattr(aot.importlib.util, "module_from_spec", lambda spec: loads.append(1) or real(spec))
    got: list[Any] = []
    threads = [threading.Thread(target=lambda: got.append(aot._loaded())) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(loads) == 1 and len(got) == 8 and all(m is got[0] is not None for m in got)


def test_the_makefile_reruns_the_build_when_any_source_of_it_changes() -> None:
    """The Makefile's AOT_SOURCES (what reruns `make setup`'s build) names every file of
    aot.SOURCE_MODULES (what the build's digest covers): a source missing there would leave the
    build stale, and every process on the JIT, after an edit."""
    import re

    text = (Path(__file__).resolve().parents[1] / "Makefile").read_text()
    listed = re.search(r"^AOT_SOURCES := (.*?)(?<!\\)\n", text, re.S | re.M)
    assert listed is not None
    files = {w.replace("$(PKG)/", "") for w in listed.group(1).replace("\\\n", " ").split()}
    package = Path(aot.__file__).resolve().parent
    wanted = {str(Path(aot.importlib.util.find_spec(m).origin).relative_to(package)) for m in aot.SOURCE_MODULES}
    assert files == wanted
