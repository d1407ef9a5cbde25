"""The machine a bench ran on, in one line.

Figures at a basin's edge depend on it at the roundoff level: numba compiles for the host CPU, and numpy picks
its SIMD kernels and OpenBLAS its kernels by CPU. The same code traced figure 5.8 at 1e-4 with 4266 evaluations
on an Intel machine with AVX-512 and with 4415 on an AMD EPYC without it (docs/stability_basins.md). So every
bench prints this line next to its figures.
"""

from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what the platform module knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def describe() -> str:
    """'machine: <CPU model>, <n> cores, numba target <llvm cpu>, numpy SIMD <features>'."""
    parts = [f"machine: {cpu_model()}", f"{os.cpu_count()} cores"]
    try:
        import llvmlite.binding as llvm

        parts.append(f"numba target {llvm.get_host_cpu_name()}")
    except ImportError:
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features

        simd = [name for name in ("AVX512F", "AVX2", "FMA3") if features.get(name)]
        parts.append(f"numpy SIMD {'+'.join(simd) or 'baseline'}")
    except ImportError:
        pass
    return ", ".join(parts)


if __name__ == "__main__":
    print(describe())
