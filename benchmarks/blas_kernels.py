"""One line on the BLAS a benchmark runs on: which library, which kernels, how many threads.

OpenBLAS picks its kernels for the processor when it loads, unless ``OPENBLAS_CORETYPE`` names
them; some machines set it (with ``OPENBLAS_L2_SIZE``) in their environment, because older OpenBLAS
builds compute wrong results on their processors. The current wheels' choice is then overruled:
on this project's machines, Haswell kernels instead of SkylakeX. Both solvers of a benchmark run on
the same BLAS, so their ratio is a fair one either way, but the times are not those a user gets.
"""

from __future__ import annotations

import os


def describe() -> str:
    """``# BLAS: ...`` for the top of a benchmark's output (loads scipy's BLAS first)."""
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS, which the solvers use)
    from threadpoolctl import threadpool_info

    libraries = [
        f"{info.get('internal_api')} {info.get('version')} ({info.get('architecture')} kernels, "
        f"{info.get('num_threads')} threads)"
        for info in threadpool_info()
        if info.get("user_api") == "blas"
    ]
    forced = [f"{name}={os.environ[name]}" for name in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if name in os.environ]
    return "# BLAS: " + "; ".join(libraries) + (f"; set in the environment: {' '.join(forced)}" if forced else "")
