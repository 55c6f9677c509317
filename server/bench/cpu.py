"""Whose CPU time a benchmark window used: this benchmark's processes, everything else on
the machine, and the hypervisor's steal (Linux ``/proc``; other systems report nothing).

An overrun burst is only evidence against the control loop if nothing else wanted the
cores at the time: the real-time benchmarks print the other processes' share beside their
overruns, so a run disturbed by a foreign job says so instead of looking like a capacity
limit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100  # [1/s] /proc time unit


def process_tree(pid: int) -> list[int]:
    """``pid`` and its child processes (the control workers)."""
    found = [pid]
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            found.append(int(entry.name))
    return found


@dataclass(frozen=True)
class CpuSample:
    """Cumulative CPU time [s] at one instant (all zero where /proc is missing)."""

    busy: float  # every process on the machine (user, nice, system, irq, softirq)
    steal: float  # taken by the hypervisor
    ours: float  # the benchmark's process tree (user + system, reaped children included)


@dataclass(frozen=True)
class CpuShare:
    """CPU used in a window, in cores (1.0 = one core busy for the whole window)."""

    ours: float
    others: float  # the rest of the machine
    steal: float

    def words(self) -> str:
        return f"cpu: ours {self.ours:.2f}, others {self.others:.2f}, steal {self.steal:.2f} cores"


def sample(pid: int) -> CpuSample:
    """The machine's and ``pid``'s tree's CPU time so far."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return CpuSample(0.0, 0.0, 0.0)
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(x) for x in fields[:8])
    return CpuSample((user + nice + system + irq + softirq) / TICK, steal / TICK, _ours(pid))


def _ours(pid: int) -> float:
    total = 0
    for proc in process_tree(pid):
        try:
            stat = Path(f"/proc/{proc}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # exited between the listing and the read
        # utime, stime, and cutime, cstime of the children it reaped (fields 14-17)
        total += sum(int(x) for x in stat[11:15])
    return total / TICK


def share(before: CpuSample, after: CpuSample, seconds: float) -> CpuShare:
    """The cores each party used between two samples ``seconds`` apart."""
    if seconds <= 0.0:
        return CpuShare(0.0, 0.0, 0.0)
    ours = max(0.0, after.ours - before.ours)
    others = max(0.0, after.busy - before.busy - ours)
    return CpuShare(
        ours / seconds, others / seconds, max(0.0, after.steal - before.steal) / seconds
    )
