"""The loop thread's real-time settings (`[daemon] realtime_priority`, `lock_memory`,
`cpu_affinity`), applied when permitted: each is asked for, and `smactl run` says which it got
and which it was refused and why (an event and a line), without stopping: a refused setting
leaves the loop as it would be without it, which is how it ran before.

- `realtime_priority`: SCHED_FIFO at that priority for the loop's thread alone (applied from
  that thread after the log writer and the socket threads have started, so they stay at normal
  priority). Needs `LimitRTPRIO=` (the shipped unit has 90), CAP_SYS_NICE or root.
- `lock_memory`: `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page of the process is swapped out or
  faulted in mid-period. Needs `LimitMEMLOCK=infinity` (the unit) or root: under a finite limit
  it is refused, since every future page would count against it and an allocation past it
  would fail mid-run.
- `cpu_affinity`: the loop's thread on these CPUs (e.g. one isolated with `isolcpus=`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import resource
from collections.abc import Callable, Sequence
from dataclasses import dataclass

MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class Outcome:
    """One setting asked for: what, and whether it was got (else why not)."""

    setting: str
    got: bool
    detail: str

    def line(self) -> str:
        """`SCHED_FIFO 80: got`, `memory locked: refused (...)`."""
        return f"{self.setting}: got" if self.got else f"{self.setting}: refused ({self.detail})"


def apply(priority: int | None, lock_memory: bool, cpus: Sequence[int] | None) -> list[Outcome]:
    """Applies what is asked for to the calling thread (and, for the memory, the process)."""
    out = []
    if cpus is not None:
        out.append(_try(f"CPUs {sorted(cpus)}", lambda: os.sched_setaffinity(0, set(cpus))))
    if lock_memory:
        out.append(_try("memory locked", _mlockall, "set LimitMEMLOCK=infinity or CAP_IPC_LOCK"))
    if priority is not None:
        param = os.sched_param(priority)
        out.append(
            _try(
                f"SCHED_FIFO {priority}",
                lambda: os.sched_setscheduler(0, os.SCHED_FIFO, param),
                "raise LimitRTPRIO or grant CAP_SYS_NICE",
            )
        )
    return out


def _try(setting: str, call: Callable[[], object], hint: str = "") -> Outcome:
    try:
        call()
    except OSError as err:
        why = err.strerror or str(err)
        return Outcome(setting, False, f"{why}; {hint}" if hint else why)
    return Outcome(setting, True, "")


def _mlockall() -> None:
    # Under a finite RLIMIT_MEMLOCK (and without root's CAP_IPC_LOCK) MCL_FUTURE would make an
    # allocation past the limit fail mid-run: refused up front instead.
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and os.geteuid() != 0:
        raise OSError(
            errno.EPERM,
            f"RLIMIT_MEMLOCK is {soft} bytes: locking every future page could fail an "
            "allocation mid-run",
        )
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
