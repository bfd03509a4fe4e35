"""The project's C++ operators: built at first use, loaded into torch, or reported missing.

``torchtrack/csrc/`` holds the sources of one library that registers, in the ``torchtrack``
namespace:

- ``pose_cost``, ``pose_cost_total``, ``trapezoid_sums``, ``simd``: the likelihood
  (:mod:`torchtrack.likelihood.op`);
- ``edge_map_exact``, ``grey_levels``: the framework's edge map (:func:`torchtrack.observe.edges.edge_map`);
- ``plate_foreground``: the single-colour background model's per-pixel test
  (:meth:`torchtrack.observe.plate.RecordingBackground.foreground_raw`);
- ``plate_mode``: a recording's plate as the per-pixel mode (:func:`torchtrack.observe.plate.estimate_plate`);
- ``mixture_foreground``: the mixture model's per-pixel test
  (:func:`torchtrack.observe.background.classify_foreground`).

The sources are built at first use with :func:`torch.utils.cpp_extension.load` (the system's
C++ compiler, ``$CXX`` or ``c++``, and ninja; 10-30 s on two cores) into the torch
extensions cache (``$TORCH_EXTENSIONS_DIR``, default ``~/.cache/torch_extensions``), under a
name keyed by a hash of the sources and flags, so that an edited source rebuilds and later
processes load the cached library. Nothing requires it: where no compiler is found or the
build fails, :func:`available` is False, with ONE warning per process, and every caller takes
its torch path.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import warnings
from pathlib import Path

import torch

__all__ = ["CSRC", "SOURCES", "TORCH_SLOWDOWN", "available", "failure", "require"]

CSRC = Path(__file__).resolve().parent / "csrc"
#: The library's sources: the compiled files, then the headers they include.
SOURCES = ("pose_cost.cpp", "edges.cpp", "foreground.cpp", "mixture.cpp", "pose_cost.h", "geometry.h", "dispatch.h", "lanes.h", "sampling.h",
           "coverage.h")
_COMPILED = ("pose_cost.cpp", "edges.cpp", "foreground.cpp", "mixture.cpp")
_CFLAGS = ["-O3", "-ffp-contract=off", "-fno-fast-math", "-fno-trapping-math", "-fno-math-errno", "-Wno-psabi"]
_OPENMP = ["-fopenmp"]
#: The measured slowdown of the likelihood's torch path against the operator (float32, one
#: thread, 4 views 640x480, ``scripts/bench_likelihood.py``), for the fallback's warning.
TORCH_SLOWDOWN = "about 40-50x slower (20x with the two-way term)"

_loaded = False
_failed: str | None = None


def _source_key(flags: list[str]) -> str:
    h = hashlib.sha256()
    for name in SOURCES:
        h.update(name.encode())
        h.update((CSRC / name).read_bytes())
    h.update(" ".join(flags).encode())
    h.update(torch.__version__.encode())
    return h.hexdigest()[:16]


def _build() -> None:
    """Build (or load from the cache) the operator library and load it into torch."""
    from torch.utils import cpp_extension

    cxx = os.environ.get("CXX", "c++")
    if shutil.which(cxx) is None:
        raise RuntimeError(f"no C++ compiler: {cxx!r} (from $CXX, default 'c++') is not on the PATH")
    cpp_extension.verify_ninja_availability()
    errors = []
    for extra in (_OPENMP, []):                      # OpenMP if the compiler has it
        flags = _CFLAGS + extra
        name = f"torchtrack_pose_cost_{_source_key(flags)}"
        try:
            cpp_extension.load(name=name, sources=[str(CSRC / f) for f in _COMPILED],
                               extra_include_paths=[str(CSRC)], extra_cflags=flags,
                               extra_ldflags=extra, is_python_module=False, verbose=False)
            if errors:
                warnings.warn(f"torchtrack: the C++ operators were built without OpenMP "
                              f"(one thread) because the OpenMP build failed ({errors[0]})",
                              RuntimeWarning, stacklevel=3)
            return
        except Exception as exc:  # noqa: BLE001 - a compiler error, a missing tool
            errors.append(f"{type(exc).__name__}: {str(exc).strip()[-300:]}")
    raise RuntimeError(errors[0])


def available() -> bool:
    """Whether the operator is loaded (building it on first call); never raises.

    Where it cannot be built, warns once (why, and how much slower the torch path is).
    """
    global _loaded, _failed
    if not _loaded and _failed is None:
        if hasattr(torch.ops.torchtrack, "pose_cost"):          # loaded by another copy
            _loaded = True
        else:
            try:
                _build()
                _loaded = True
            except Exception as exc:  # noqa: BLE001 - any failure means: use the torch path
                _failed = f"{type(exc).__name__}: {exc}"
                warnings.warn(f"torchtrack: the C++ operator torchtrack::pose_cost is "
                              f"unavailable ({_failed}); PoseCost and the edge maps use the torch path on the CPU, PoseCost "
                              f"{TORCH_SLOWDOWN} (a C++ compiler and ninja make it available)",
                              RuntimeWarning, stacklevel=2)
    return _loaded


def require() -> None:
    """Raise where the library is unavailable (saying why)."""
    if not available():
        raise RuntimeError(f"the C++ operator torchtrack::pose_cost is unavailable: {_failed}")




def failure() -> str | None:
    """Why the library could not be built (None where it is loaded or not yet tried)."""
    return _failed
