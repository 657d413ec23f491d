"""The load benchmarks' HTTP client: open-loop GETs, paced from the start, never waiting for slow replies
(a slow server shows as latency and ``late`` sends, not as a lower rate)."""
from __future__ import annotations

import math
import threading
import time
from typing import Sequence


def nearest_rank(xs: list[float], q: float) -> float:
    """The ``q``-th percentile of ``xs`` by nearest rank (a value that occurred); NaN for none."""
    if not xs:
        return math.nan
    s = sorted(xs)
    return s[min(len(s) - 1, int(math.ceil(q / 100.0 * len(s))) - 1)]


def open_loop_gets(base_url: str, paths: Sequence[str], rate_hz: float, duration_s: float, threads: int) -> dict:
    """``rate_hz`` GETs per second for ``duration_s`` over ``threads`` clients, cycling through ``paths``.
    Returns requests, elapsed_s, codes (status or exception name -> count), late (sends more than one
    period behind), p50_ms, p99_ms."""
    import httpx

    lat, codes, late = [], {}, [0]
    lock = threading.Lock()
    start = time.perf_counter() + 0.2
    period = threads / rate_hz
    n = int(duration_s * rate_hz / threads)

    def worker(k: int) -> None:
        with httpx.Client(base_url=base_url, timeout=5.0) as c:
            for i in range(n):
                wait = start + (i + k / threads) * period - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                elif wait < -period:
                    with lock:
                        late[0] += 1
                t = time.perf_counter()
                try:
                    code = str(c.get(paths[(i * threads + k) % len(paths)]).status_code)
                except httpx.HTTPError as err:
                    code = type(err).__name__
                with lock:
                    lat.append(time.perf_counter() - t)
                    codes[code] = codes.get(code, 0) + 1

    ws = [threading.Thread(target=worker, args=(k,)) for k in range(threads)]
    for w in ws:
        w.start()
    for w in ws:
        w.join()
    return {"requests": len(lat), "elapsed_s": time.perf_counter() - start, "codes": codes, "late": late[0],
            "p50_ms": nearest_rank(lat, 50) * 1e3, "p99_ms": nearest_rank(lat, 99) * 1e3}
