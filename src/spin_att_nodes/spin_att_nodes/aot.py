"""The pipeline's compiled loops built ahead of time (issue 14): one extension module, loaded in
about a millisecond, where numba's JIT costs every process its import and its disk cache.

A process that runs a numba kernel first imports numba (0.2 s, with scipy.linalg for its BLAS
check) and builds its typing and target contexts at the first call (0.26 s; each further kernel
then loads from the disk cache in ~15 ms): ~0.6-0.9 CPU s, paid by `spin-att process`'s tracker
worker before its first burst, by its main process before the first attitude batch, and by
`spin-att graph` before it forks its nodes. ``make setup`` (``python -m spin_att_nodes.aot
build``) compiles the kernels of :data:`EXPORTS` with numba's ahead-of-time compiler
(``numba.pycc``) into ``_aot/`` beside this file, for this machine's CPU; the functions are
numba's own compilation of the same Python source (each export calls its JIT dispatcher, so
the kernel keeps its options: ``nogil``, ``error_model``), and their results are the JIT's bit
for bit (``tests/test_aot.py``).

:func:`kernels` is how the pipeline reaches its kernels: an attribute is the ahead-of-time
function when the build is there and current (:func:`build_status`) and the call's arguments
have the exported types (dtype, dimensions, layout, writability; else the call goes to the JIT
with the same arguments, which compiles or loads what it needs), and numba's JIT otherwise.
``SPIN_ATT_AOT=0`` uses the JIT everywhere. A build is current when it was made from the same
kernel sources, numba, Python and CPU (a checkout edited after ``make setup``, or moved to
another machine, falls back to the JIT until the next ``make setup``).

``numba.pycc`` is pending deprecation in numba (a replacement is announced, not released);
numba stays pinned, and without a C compiler or without the build everything runs on the JIT.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import os
import platform
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

AOT_ENV = "SPIN_ATT_AOT"
"""``0``: every kernel from numba's JIT (the build is not loaded)."""
AOT_DIR = Path(__file__).resolve().parent / "_aot"
"""Where ``build`` writes the extension and its stamp (ignored by git; made by ``make setup``)."""
MODULE_NAME = "_spin_att_aot"
STAMP_NAME = f"{MODULE_NAME}.json"


@dataclass(frozen=True)
class Export:
    """One kernel of ``module``'s ``name`` built for one signature.

    ``args``: one word per argument, ``i8``, ``f8`` or ``b1`` for a scalar, ``<dtype>[<ndim>]``
    for a C-contiguous writable array, ``[<ndim>,ro]`` read-only, ``[<ndim>,A]`` any layout
    (dtype ``f4``, ``f8``, ``c16``, ``i1``, ``i8``, ``b1``): the signatures the pipeline calls
    with on its default configuration (other calls take the JIT). ``factory``: the module's
    function that returns the JIT dispatcher, for a kernel compiled on first use; else
    ``name`` is the module's dispatcher itself.
    """

    module: str
    name: str
    args: str
    factory: str | None = None

    @property
    def symbol(self) -> str:
        """The extension's name for it (``gnss_kernels__banks_sums``)."""
        return f"{self.module.removeprefix('spin_att_nodes.').replace('.', '_')}__{self.name}"


_G, _A = "spin_att_nodes.gnss.kernels", "spin_att_nodes.attitude.kernels"
EXPORTS: tuple[Export, ...] = (
    Export(_G, "banks_sums", "f4[1] i8[1] i8[1] i8 f4[2] f4[3] i1[2] f8[1] f8[1] i8[1] i8[1] i8[1] f4[5]"),
    Export(_G, "block_power", "c16[3] f8[2]"),
    Export(_G, "cmul32_pairs", "f4[1] f4[1] f4[1]"),
    Export(_G, "copy_vector", "f8[1] f8[1]"),
    Export(_G, "noise_code_sums", "f4[2,ro] f4[1] i8 i8 f4[3]"),
    Export(_G, "rts_backward", "f8[2] f8[2] f8[4,ro] f8[4,ro] f8[3,ro] f8[3,ro] f8[2,ro] b1 f8[3] f8[4]"),
    Export(_G, "shifted_products", "c16[3] i8[1] i8 c16[1,ro] c16[3]"),
    Export(_G, "srif_bit_filter",
           "f8[3] f8[4] b1[2] b1[2] f8[3] f8[2] f8[2] f8[2] f8[2] i8 f8 f8[4] f8[4] f8[3] f8[3] f8[2] i1[2]"),
    Export(_A, "fix_rows", "f8[2] f8[1] i8[1] i8 i8 f8 f8[1] i8[2] f8[2] f8[1]"),
    Export(_A, "screen_costs", "f8[2] f8[2] f8[2] f8[1] f8[1] i8[1] i8 i8 f8 f8[1]"),
    Export(_A, "screen_refine", "f8[2] f8[2] f8[2] f8[1] f8[1] i8[1] i8 i8 f8 i8 f8 f8[1]"),
    Export(_A, "lambda_ltdl", "f8[2] f8[2] f8[1]"),
    Export(_A, "lambda_reduce", "f8[2] f8[1] f8[2]"),
    Export(_A, "lambda_search", "f8[2] f8[1] f8[1] f8[2] f8[1] i8"),
    Export("spin_att_nodes.attitude.mag_hci_kernels", "mag_rows",
           "f8[2] f8[4] f8[4,A] i8[1] f8[2] f8[2] f8[1] f8[1] f8 f8[2] f8[3] f8[3] f8[2]"),
    Export("spin_att_nodes.attitude.mag_hci_kernels", "hci_rows",
           "f8[2] f8[4] f8[4,A] f8[3,A] i8[1] f8[2] f8[2] f8[1] f8[1] f8 f8[2] f8[3] f8[2] f8[2] f8[3]"),
    Export("spin_att_nodes.attitude.dynamics", "_rk4",
           "f8[1] f8[3] i8[1,A] i8[1,A] f8[2] f8[2] f8[1] f8 f8[2] f8[2] f8[1] f8[1] f8[2]", factory="_rk4_kernel"),
    Export("spin_att_nodes.attitude.pattern", "_harmonics",
           "f8[2] i8[1] i8[1] b1[1] f8[1] f8[1] f8[2] f8[2] f8[2] f8[1] f8[1]", factory="_harmonics_kernel"),
)
"""Every kernel that the default flight's ``process`` and ``graph`` call, with its signature."""

SOURCE_MODULES = ("spin_att_nodes.aot", "spin_att_nodes.gnss.bank_taps",
                  *sorted({e.module for e in EXPORTS}))
"""The modules whose source a build is made from (the kernels and what they compile in); the
Makefile's ``AOT_SOURCES`` (what reruns the build) names the same files (``tests/test_aot.py``)."""

_DTYPES = {"f4": np.dtype(np.float32), "f8": np.dtype(np.float64), "c16": np.dtype(np.complex128),
           "i1": np.dtype(np.int8), "i8": np.dtype(np.int64), "b1": np.dtype(np.bool_)}
_SCALARS: dict[str, tuple[type, ...]] = {"i8": (int, np.int64), "f8": (float, np.float64), "b1": (bool, np.bool_)}
_C_CONTIGUOUS, _ALIGNED, _WRITEABLE = 0x1, 0x100, 0x400
"""numpy's ``NPY_ARRAY_C_CONTIGUOUS``, ``NPY_ARRAY_ALIGNED``, ``NPY_ARRAY_WRITEABLE`` (``flags.num``)."""


class AotError(RuntimeError):
    """The ahead-of-time build failed (no C compiler, a kernel that does not compile)."""


@dataclass(frozen=True)
class _Arg:
    """One parsed word of :attr:`Export.args`."""

    dtype: str
    ndim: int  # 0: a scalar
    layout: str  # "C", or "A" (any)
    readonly: bool

    @classmethod
    def parse(cls, word: str) -> _Arg:
        if "[" not in word:
            if word not in _SCALARS:
                raise ValueError(f"aot: unknown scalar type {word!r}")
            return cls(word, 0, "C", False)
        dtype, _, rest = word.partition("[")
        ndim, *flags = rest.rstrip("]").split(",")
        if dtype not in _DTYPES or not set(flags) <= {"ro", "A"}:
            raise ValueError(f"aot: bad argument {word!r}")
        return cls(dtype, int(ndim), "A" if "A" in flags else "C", "ro" in flags)

    @property
    def required_flags(self) -> int:
        """The array flags (``ndarray.flags.num``) a value must have: aligned, C-contiguous unless
        any layout, writable unless read-only."""
        return (_ALIGNED | (0 if self.layout == "A" else _C_CONTIGUOUS)
                | (0 if self.readonly else _WRITEABLE))

    def numba_type(self) -> Any:
        from numba import types

        scalar: Any = {"f4": types.float32, "f8": types.float64, "c16": types.complex128, "i1": types.int8,
                  "i8": types.int64, "b1": types.boolean}[self.dtype]
        layout: Any = self.layout  # "C" or "A"
        return scalar if self.ndim == 0 else types.Array(scalar, self.ndim, layout, readonly=self.readonly)


def _args(export: Export) -> tuple[_Arg, ...]:
    return tuple(_Arg.parse(w) for w in export.args.split())


def _source_digest() -> str:
    """sha256 over the kernel sources (:data:`SOURCE_MODULES`), numba's version, Python's, the CPU."""
    h = hashlib.sha256()
    for name in SOURCE_MODULES:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise AotError(f"aot: module {name} not found")
        h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes())
    for dist in ("numba", "llvmlite", "numpy"):
        h.update(f"{dist}={_version(dist)}\0".encode())
    h.update(f"{sys.version}\0{platform.machine()}\0{_cpu_flags()}".encode())
    return h.hexdigest()


@cache
def _version(dist: str) -> str:
    """``dist``'s installed version, from its ``.dist-info`` directory's name beside the package
    (~0.3 ms; ``importlib.metadata`` scans every path entry: ~9 ms a distribution)."""
    spec = importlib.util.find_spec(dist)
    if spec is None or spec.origin is None:
        return "-"
    infos = sorted(p.name for p in Path(spec.origin).parent.parent.glob(f"{dist}-*.dist-info"))
    return infos[-1] if infos else "-"


def _cpu_flags() -> str:
    """The CPU's feature flags (``/proc/cpuinfo``): a build uses this CPU's instructions."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def build_status(directory: Path = AOT_DIR) -> str:
    """``"current"``, or why the build in ``directory`` is not used (one line)."""
    if os.environ.get(AOT_ENV, "1") == "0":
        return f"off ({AOT_ENV}=0)"
    stamp = directory / STAMP_NAME
    try:
        made = json.loads(stamp.read_text())
    except (OSError, ValueError):
        return f"not built ({stamp} missing: make setup)"
    if made.get("digest") != _source_digest():
        return "stale (kernel sources, numba, Python or CPU changed since it was built: make setup)"
    if _extension(directory) is None:
        return f"not built ({directory}/{MODULE_NAME}.so missing: make setup)"
    return "current"


def _extension(directory: Path) -> Path | None:
    """The built extension module's file in ``directory``, if any."""
    return next((p for p in sorted(directory.glob(f"{MODULE_NAME}.*")) if p.suffix in (".so", ".pyd")), None)


_LOAD_LOCK = threading.Lock()


def _loaded() -> Any:
    """The extension module when :func:`build_status` is current, else None (loaded once, under
    the lock: a stage's warm-up thread and the stream's may ask at the same moment)."""
    with _LOAD_LOCK:
        return _load_extension()


@cache
def _load_extension() -> Any:
    path = _extension(AOT_DIR) if build_status() == "current" else None
    if path is None:
        return None
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
    if spec is None or spec.loader is None:
        return None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _jit(module: str, name: str, factory: str | None = None) -> Callable[..., Any]:
    """numba's JIT function ``name`` of ``module`` (``factory()`` of it when given; imports numba)."""
    mod = importlib.import_module(module)
    fn: Callable[..., Any] = getattr(mod, factory)() if factory is not None else getattr(mod, name)
    return fn


class _Checked:
    """The built function for calls whose arguments have its types; the JIT for any other."""

    def __init__(self, built: Callable[..., Any], args: Sequence[_Arg], export: Export) -> None:
        self._built, self._export = built, export
        self._scalars = tuple((i, _SCALARS[a.dtype]) for i, a in enumerate(args) if a.ndim == 0)
        self._arrays = tuple((i, a.ndim, _DTYPES[a.dtype], a.required_flags) for i, a in enumerate(args) if a.ndim)
        self._n = len(args)
        self._jit: Callable[..., Any] | None = None
        self.__doc__ = f"{export.module}.{export.name}, built ahead of time ({export.args})"

    def accepts(self, values: tuple[Any, ...]) -> bool:
        """Whether every value has its argument's type as numba would type it (so the build's code
        is the JIT's): a scalar's Python or numpy type, an array's dimensions, dtype and
        :attr:`_Arg.required_flags`."""
        if len(values) != self._n:
            return False
        for i, kinds in self._scalars:
            if type(values[i]) not in kinds:
                return False
        for i, ndim, dtype, flags in self._arrays:
            v = values[i]
            if type(v) is not np.ndarray or v.ndim != ndim or v.dtype != dtype or v.flags.num & flags != flags:
                return False
        return True

    def __call__(self, *values: Any) -> Any:
        if self.accepts(values):
            return self._built(*values)
        if self._jit is None:
            self._jit = _jit(self._export.module, self._export.name, self._export.factory)
        return self._jit(*values)


@cache
def entry(module: str, name: str) -> Callable[..., Any]:
    """``module``'s kernel ``name``: built ahead of time when :func:`build_status` is current and
    it is in :data:`EXPORTS`, else numba's JIT function."""
    export = next((e for e in EXPORTS if e.module == module and e.name == name), None)
    built = _loaded()
    if export is None or built is None:
        return _jit(module, name, export.factory if export else None)
    return _Checked(getattr(built, export.symbol), _args(export), export)


class Kernels:
    """``module``'s kernels by attribute (``kernels("spin_att_nodes.gnss.kernels").banks_sums``):
    each :func:`entry`, resolved at its first use; importing this imports no numba."""

    def __init__(self, module: str) -> None:
        self._module = module

    def __getattr__(self, name: str) -> Callable[..., Any]:
        if name.startswith("__"):
            raise AttributeError(name)
        fn = entry(self._module, name)
        setattr(self, name, fn)
        return fn


@cache
def kernels(module: str) -> Kernels:
    """The kernels of ``module`` (:class:`Kernels`)."""
    return Kernels(module)


def build(directory: Path = AOT_DIR) -> Path:
    """Compile :data:`EXPORTS` into ``directory/_spin_att_aot.<ext>`` (numba.pycc, this CPU),
    then write the stamp that :func:`build_status` checks; returns the extension's path.

    Raises:
        AotError: the compiler failed (the message names the kernel, or the C build's error).
    """
    import warnings

    from numba.core.errors import NumbaPendingDeprecationWarning

    typing: Any = importlib.import_module("numba.core.typing")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        pycc: Any = importlib.import_module("numba.pycc")
    compiler: Any = importlib.import_module("numba.pycc.compiler")

    class _GilFreeFlags(compiler.Flags):  # type: ignore[misc]
        """pycc's entry points release the GIL as the JIT's ``nogil`` kernels do (threads)."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.release_gil = True

    directory.mkdir(parents=True, exist_ok=True)
    cc = pycc.CC(MODULE_NAME)
    cc.output_dir = str(directory)
    cc.target_cpu = "host"
    cc.verbose = False
    for export in EXPORTS:
        dispatcher: Any = _jit(export.module, export.name, export.factory)
        types = tuple(a.numba_type() for a in _args(export))
        try:
            dispatcher.compile(types)
            result = dispatcher.overloads[types]
        except Exception as exc:
            raise AotError(f"aot: {export.module}.{export.name}{export.args!r}: {type(exc).__name__}: {exc}") from None
        names = ", ".join(f"a{i}" for i in range(len(types)))
        scope: dict[str, Any] = {"kernel": dispatcher}
        exec(f"def call({names}):\n    return kernel({names})\n", scope)
        cc.export(export.symbol, typing.signature(result.signature.return_type, *types))(scope["call"])
    digest = _source_digest()
    for old in directory.glob(f"{MODULE_NAME}.*"):
        old.unlink()
    saved, compiler.Flags = compiler.Flags, _GilFreeFlags
    try:
        cc.compile()
    except Exception as exc:
        raise AotError(f"aot: building {MODULE_NAME} failed: {type(exc).__name__}: {exc}") from None
    finally:
        compiler.Flags = saved
    (directory / STAMP_NAME).write_text(json.dumps({"digest": digest, "exports": [e.symbol for e in EXPORTS]}, indent=1))
    path = _extension(directory)
    if path is None:
        raise AotError(f"aot: numba.pycc wrote no {MODULE_NAME} extension into {directory}")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m spin_att_nodes.aot build|status``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m spin_att_nodes.aot", description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=("build", "status"))
    args = parser.parse_args(argv)
    if args.command == "status":
        print(f"aot: {build_status()}")
        return 0
    t0 = time.perf_counter()
    try:
        path = build()
    except AotError as exc:
        print(f"{exc}; the kernels run on numba's JIT", file=sys.stderr)
        return 1
    print(f"aot: {len(EXPORTS)} kernels built into {path} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
