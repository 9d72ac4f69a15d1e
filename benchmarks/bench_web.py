"""Load test of the live tuner, and its redraw budget, on loopback only.

Starts ``headingctl serve --port 0`` (a server process of its own, bound to 127.0.0.1,
with the paper's vehicle) and waits until it answers. Then:

1. **Load**: ``--requests`` ``POST /simulate`` requests (the paper's 4 m/s case, a 5 s run
   at 1 ms, Kp stepping through 0.3-3 as a slider would) from ``--clients`` concurrent
   clients (threads, one ``httpx.Client`` each, keep-alive); prints the latency of each
   request as seen by the client (p50, p95, max), the throughput, and how many failed (any
   status other than 200, or a transport error).
2. **Redraw budget**: one client, as the page while a slider moves: ``--budget-runs``
   requests one after another, each a 5 s run simulated and answered (p50, p95, max
   against the 100 ms budget); and, where Playwright and Debian's chromium are installed,
   the page itself in headless chromium: the Kp field set to ``--budget-runs`` values, each
   time waiting for the redraw, the page's own input-to-redraw times (``window.tuner``).

Exits 1 if any request failed. The server is stopped (SIGINT) at the end. Traffic goes
to 127.0.0.1 only; the run is bounded by the request counts and a timeout. Usage::

    python benchmarks/bench_web.py [--requests 200] [--clients 8] [--budget-runs 50]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

#: Longest the whole run may take [s].
TIMEOUT = 300.0


def body(i: int) -> dict:
    """The i-th request: the paper's 4 m/s case with Kp swept log-uniformly over 0.3-3."""
    return {"speed": 4.0, "kp": round(0.3 * 10 ** ((i % 50) / 49), 6)}


def load(base: str, requests: int = 200, clients: int = 8) -> dict:
    """Send ``requests`` simulate requests from ``clients`` threads; latencies and failures.

    Returns
    -------
    dict
        ``latencies`` [s] of the successful requests, ``failures`` (index, status or
        error), ``wall`` [s].
    """
    assert base.startswith(("http://127.", "http://localhost", "http://[::1]")), base
    per = [list(range(k, requests, clients)) for k in range(clients)]

    def client(indices: list[int]) -> list[tuple[int, float, object]]:
        out = []
        with httpx.Client(base_url=base, timeout=60.0) as c:
            for i in indices:
                t0 = time.perf_counter()
                try:
                    r = c.post("/simulate", json=body(i))
                    status: object = r.status_code
                    if status == 200 and "settling_time" not in r.json():
                        status = "no metrics"
                except httpx.HTTPError as e:
                    status = type(e).__name__
                out.append((i, time.perf_counter() - t0, status))
        return out

    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as ex:
        results = [r for part in ex.map(client, per) for r in part]
    wall = time.perf_counter() - t0
    return {
        "latencies": [dt for _, dt, s in results if s == 200],
        "failures": [(i, s) for i, _, s in results if s != 200],
        "wall": wall,
    }


#: The redraw budget: a 5 s run simulated, answered and drawn within a frame or so [s].
BUDGET = 0.100


def percentiles(values: list[float]) -> tuple[float, float, float]:
    """p50, p95 and the largest of ``values``."""
    lat = sorted(values)
    p = statistics.quantiles(lat, n=100, method="inclusive") if len(lat) > 1 else lat * 99
    return p[49], p[94], lat[-1]


def sequential(base: str, runs: int) -> list[float]:
    """``runs`` simulate requests one after another from one client: their latencies [s]."""
    out = []
    with httpx.Client(base_url=base, timeout=60.0) as c:
        for i in range(runs):
            t0 = time.perf_counter()
            r = c.post("/simulate", json=body(i))
            dt = time.perf_counter() - t0
            r.raise_for_status()
            out.append(dt)
    return out


def in_browser(base: str, runs: int) -> list[float] | str:
    """The page's input-to-redraw times [s] for ``runs`` Kp values, or why not measured."""
    import shutil

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return "not measured: the playwright package is not installed"
    chromium = os.environ.get("HEADINGCTL_CHROMIUM") or shutil.which("chromium")
    if chromium is None:
        return "not measured: Debian's chromium is not installed"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(base + "/")
        page.wait_for_function("() => window.tuner.ready && window.tuner.lastBound")
        for i in range(runs):
            kp = body(i + 1)["kp"]
            n = page.evaluate("() => window.tuner.latencies.length")
            page.fill("#kp", str(kp))  # one input event, as one slider step
            page.wait_for_function("(n) => window.tuner.latencies.length > n", arg=n)
        latencies = page.evaluate("() => window.tuner.latencies")
        browser.close()
    return [x / 1e3 for x in latencies[-runs:]]


def budget_line(what: str, lat: list[float]) -> str:
    p50, p95, top = percentiles(lat)
    within = sum(x <= BUDGET for x in lat)
    return (
        f"{what}: p50 {p50 * 1e3:.1f} ms, p95 {p95 * 1e3:.1f} ms, max {top * 1e3:.1f} ms; "
        f"{within} of {len(lat)} within the {BUDGET * 1e3:.0f} ms budget"
    )


def summary(res: dict, requests: int, clients: int) -> str:
    lat = res["latencies"]
    if not lat:
        return f"{requests} requests from {clients} clients: all failed"
    p50, p95, top = percentiles(lat)
    return (
        f"{requests} simulate requests (5 s run at 1 ms each) from {clients} concurrent "
        f"clients: {len(res['failures'])} failed; latency p50 {p50 * 1e3:.1f} ms, p95 "
        f"{p95 * 1e3:.1f} ms, max {top * 1e3:.1f} ms; {len(lat) / res['wall']:.0f} "
        f"requests/s over {res['wall']:.2f} s"
    )


def start_server() -> tuple[subprocess.Popen, str]:
    """``headingctl serve --port 0`` in a process of its own; its base URL."""
    src = Path(__file__).resolve().parents[1] / "src"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(src), *filter(None, [os.environ.get("PYTHONPATH")])]),
    }
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from headingctl.cli import main; sys.exit(main())",
            "serve",
            "--port",
            "0",
            "--host",
            "127.0.0.1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    line = proc.stdout.readline()  # "headingctl serve: ... is at http://127.0.0.1:PORT/ ..."
    try:
        url = next(w for w in line.split() if w.startswith("http://127.0.0.1:")).rstrip("/")
    except StopIteration:
        proc.kill()
        raise SystemExit(f"the server did not start: {line!r}") from None
    t0 = time.monotonic()
    while True:  # until the server has finished starting (its warm-up run)
        try:
            if httpx.get(url + "/limits", timeout=5.0).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        if time.monotonic() - t0 > 60:
            proc.kill()
            raise SystemExit("the server did not answer within 60 s")
        time.sleep(0.1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--budget-runs", type=int, default=50)
    a = ap.parse_args()
    if not (1 <= a.requests <= 10_000 and 1 <= a.clients <= 64 and 1 <= a.budget_runs <= 1000):
        raise SystemExit(
            "--requests must be in [1, 10000], --clients in [1, 64], --budget-runs in [1, 1000]"
        )
    proc, url = start_server()
    try:
        load(url, requests=16, clients=a.clients)  # warm: every client's connection
        res = load(url, requests=a.requests, clients=a.clients)
        one = sequential(url, a.budget_runs)
        page = in_browser(url, a.budget_runs)
    finally:
        proc.send_signal(signal.SIGINT)  # the server prints "interrupted" and exits 130
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        if proc.returncode != 130:
            print(f"the server ended with status {proc.returncode}: {err.strip()}")
    print(f"server: {url} (a process of its own, {os.cpu_count()} cores)")
    print(summary(res, a.requests, a.clients))
    for i, s in res["failures"][:5]:
        print(f"  request {i}: {s}")
    print(budget_line(f"redraw budget, one client, {len(one)} runs of 5 s, request to answer", one))
    if isinstance(page, str):
        print(f"redraw budget in the page: {page}")
    else:
        print(
            budget_line(f"redraw budget in headless chromium, {len(page)} inputs to redraw", page)
        )
    return 1 if res["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
