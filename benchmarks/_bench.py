"""Helpers shared by the benchmark scripts: timing medians and a machine description."""

from __future__ import annotations

import os
import platform
import statistics
import time

import numpy as np


def median_time(fn, repeat: int, number: int = 1) -> float:
    """Median wall time of one call of ``fn``, s, over ``repeat`` batches of ``number`` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def machine() -> str:
    """CPU model, core count, Python and numpy versions, OS."""
    cpu = platform.processor() or "unknown cpu"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.system()} {platform.machine()}"
    )


def cpu_median_time(fn, repeat: int, number: int = 1) -> float:
    """Median CPU time (this process) of one call of ``fn``, s: what a shared, loaded machine does not inflate."""
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(number):
            fn()
        times.append((time.process_time() - t0) / number)
    return statistics.median(times)


RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results.json")


def write_results(benchmark: str, rows: list[dict], path: str = RESULTS) -> str:
    """Store ``rows`` (one dict per measured task, times in s) under ``benchmark`` in benchmarks/results.json.

    Other benchmarks' entries are kept, so that one file holds the latest
    figures of every script, with the machine and the date they were taken on.
    """
    import json

    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError):
        data = {}
    data[benchmark] = {
        "machine": machine(),
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "rows": rows,
    }
    tmp = path + ".part"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, sort_keys=True)
        fh.write("\n")
    os.replace(tmp, path)
    return path
