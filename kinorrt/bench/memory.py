"""A run's own peak resident memory (runs.memory): the process high-water mark, reset per run."""
from __future__ import annotations

import resource


def _vm_hwm_kib() -> int | None:
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def reset_peak_memory() -> bool:
    """Reset this process's resident-memory high-water mark (Linux: "5" to
    /proc/self/clear_refs), so `peak_memory_mb` measures from now. False where the kernel
    does not allow it (then the peak is the process's lifetime peak)."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_memory_mb() -> float:
    """Peak resident memory of this process since the last `reset_peak_memory` (MB; VmHWM),
    or since it started where /proc is not available (getrusage; Linux reports KiB)."""
    hwm = _vm_hwm_kib()
    if hwm is not None:
        return hwm / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
