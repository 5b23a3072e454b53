"""One line describing the machine a benchmark ran on."""

import os
import platform


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba
    return (f"{cpu}, {os.cpu_count()} cores, numba {numba.__version__} "
            f"({numba.get_num_threads()} threads), Python {platform.python_version()}")
