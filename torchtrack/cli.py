"""What every ``python -m torchtrack.*`` command shares: its exit codes and one-line errors.

Exit codes (the same in ``run``, ``synth``, ``experiments``, ``export``, ``evaluate`` and
``import``):

- ``0``: done;
- ``1``: a data or environment error: a file that is missing, unreadable or not what it should
  be, an output that cannot be written (a file in the way, a read-only file system, a full
  disk), a run folder in use by another process, not enough memory;
- ``2``: a usage error: an unknown or malformed flag, configuration key or value (argparse's
  own errors are 2 as well);
- ``130``: interrupted (Ctrl-C); where a run can continue, the line says how.

Every error is one line on stderr, ``error: <file or flag>: <what was expected, what came>``;
no traceback (set ``TORCHTRACK_TRACEBACK=1`` to see one for an unexpected error).
"""
from __future__ import annotations

import argparse
import errno
import os
import re
import sys
from collections.abc import Callable

__all__ = ["EXIT_DATA", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "Interrupted", "UsageError",
           "guarded", "os_error_message", "parse_size"]

EXIT_OK = 0
EXIT_DATA = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class UsageError(ValueError):
    """A flag or setting the user gave that cannot be used (exit code 2)."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with the line to print (e.g. where a run stopped and how to continue it)."""


def os_error_message(err: OSError, path=None) -> str:
    """``"<file>: <reason>"`` for an OSError, naming ``path`` where the error itself names none."""
    name = err.filename if err.filename is not None else path
    reason = err.strerror or str(err) or type(err).__name__
    friendly = {errno.ENOSPC: "no space left on the device (disk full)", errno.EROFS: "read-only file system",
                errno.EDQUOT: "disk quota exceeded"}
    if err.errno in friendly:
        standard = os.strerror(err.errno)
        reason = reason.replace(standard, friendly[err.errno]) if standard in reason else \
            f"{reason} ({friendly[err.errno]})"
    if err.filename2 is not None:
        return f"{name} -> {err.filename2}: {reason}"
    return f"{name}: {reason}" if name is not None else reason


def _usage_types() -> tuple[type, ...]:
    from torchtrack.config import ConfigError
    return (UsageError, ConfigError)


def guarded(body: Callable[[], int], prog: str = "torchtrack") -> int:
    """Runs ``body()`` (a command's work, returning its exit code) with the convention above:
    a known error becomes one line on stderr and its exit code."""
    try:
        return body()
    except SystemExit:
        raise
    except KeyboardInterrupt as err:
        line = str(err.args[0]) if isinstance(err, Interrupted) and err.args else "interrupted"
        print(f"{prog}: {line}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _usage_types() as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        print(f"error: {os_error_message(err)}", file=sys.stderr)
        return EXIT_DATA
    except MemoryError as err:
        print(f"error: out of memory{': ' + str(err) if str(err) else ''}", file=sys.stderr)
        return EXIT_DATA
    except (ValueError, KeyError, IndexError, RuntimeError, EOFError, UnicodeError) as err:
        if os.environ.get("TORCHTRACK_TRACEBACK"):
            raise
        text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
        first = text.strip().splitlines()[0] if text.strip() else type(err).__name__
        print(f"error: {first}", file=sys.stderr)
        return EXIT_DATA
    except Exception as err:  # noqa: BLE001 - the CLI's last line of defence
        if os.environ.get("TORCHTRACK_TRACEBACK"):
            raise
        text = str(err).strip().splitlines()
        print(f"error: unexpected {type(err).__name__}: {text[0] if text else ''} "
              f"(TORCHTRACK_TRACEBACK=1 shows where)", file=sys.stderr)
        return EXIT_DATA


def physical_cores() -> int:
    """Physical CPU cores this process may use: the CPUs of its affinity mask, counting
    hyperthread siblings once (from ``/sys/devices/system/cpu/*/topology``; the CPU count
    where that is not readable)."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except AttributeError:                                   # not Linux
        return max(os.cpu_count() or 1, 1)
    cores = set()
    for cpu in cpus:
        path = f"/sys/devices/system/cpu/cpu{cpu}/topology/thread_siblings_list"
        try:
            with open(path) as f:
                cores.add(f.read().strip())
        except OSError:
            cores.add(str(cpu))
    return max(len(cores), 1)


def add_threads_flag(parser) -> None:
    """``--threads N``: torch's intra-op threads (default: the physical cores, see :func:`set_threads`)."""
    parser.add_argument("--threads", type=int, metavar="N",
                        help="CPU threads (default: the physical cores; never more than the cores)")


def parse_size(text: str) -> tuple[int, int]:
    """'WxH' (e.g. 640x480) -> (width, height), each at least 16."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if not m:
        raise argparse.ArgumentTypeError(f"expected --size WxH (e.g. 640x480), got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"expected --size of at least 16x16, got {text!r}")
    return w, h


def set_threads(requested: int | None) -> int:
    """Set torch's CPU threads: ``requested`` (at most :func:`physical_cores`, with a note when
    cut), or all physical cores; returns the count. More threads than cores only oversubscribe:
    a loaded 2-core machine ran the demo about 3x slower with 2 threads than with 1."""
    import torch

    cores = physical_cores()
    if requested is None:
        count = cores
    else:
        if requested < 1:
            raise UsageError(f"--threads: expected a positive number, got {requested}")
        count = min(requested, cores)
        if requested > cores:
            print(f"note: --threads {requested} is more than the {cores} physical cores; using {cores}",
                  file=sys.stderr)
    torch.set_num_threads(count)
    return count
