"""``headingctl serve``: the command line's edge of the live tuner.

Bad options are one ``error:`` line and status 2; the server binds to loopback by default,
warns where the address is not a loopback one, serves the vehicle given, and stops on
Ctrl-C with status 130. Only loopback addresses are ever bound here.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import warnings
from pathlib import Path

import httpx
import pytest

from headingctl.cli import main
from headingctl.web import server

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "examples" / "paper-vehicle.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src")}


def serve(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", "import sys; from headingctl.cli import main; sys.exit(main())",
         "serve", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL), **kw,
    )  # fmt: skip


def refused(capsys, *args: str) -> str:
    code = main(["serve", *args])
    out, err = capsys.readouterr()
    assert code == 2 and out == "", (code, out, err)
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return err.strip()


def test_bad_options_are_one_line(capsys):
    assert (
        refused(capsys, "--port", "70000")
        == "error: --port = 70000: must be a whole number in [0, 65535]"
    )
    assert refused(capsys, "--host", "no-such-host.invalid").startswith(
        "error: --host no-such-host.invalid: not an address of this machine"
    )
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        assert refused(capsys, "--port", str(port)) == (
            f"error: --host 127.0.0.1 --port {port}: cannot listen there (Address already in use)"
        )
    assert "does-not-exist.toml" in refused(capsys, "--vehicle", "does-not-exist.toml")


def test_loopback_addresses():
    for host in ("127.0.0.1", "127.0.0.2", "localhost", "::1"):
        assert server.is_loopback(host), host
    for host in ("0.0.0.0", "::", "192.0.2.1", "no-such-host.invalid"):
        assert not server.is_loopback(host), host


def test_another_address_than_loopback_is_warned_about(monkeypatch):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        server.bind("127.0.0.1", 0).close()  # loopback: no warning
    # (no socket beyond loopback is opened in a test: the address is taken as foreign)
    monkeypatch.setattr(server, "is_loopback", lambda host: False)
    with pytest.warns(server.ServeWarning, match="--host 127.0.0.1: the tuner is served beyond"):
        server.bind("127.0.0.1", 0).close()


def test_serve_answers_with_the_vehicle_given_and_stops_on_ctrl_c():
    p = serve("--port", "0", "--vehicle", str(PAPER_TOML))
    try:
        line = p.stdout.readline()
        assert line.startswith("headingctl serve: the live tuner for ") and "Ctrl-C" in line
        url = next(w for w in line.split() if w.startswith("http://127.0.0.1:"))
        doc = httpx.get(url + "vehicle", timeout=60).json()
        assert doc["source"].endswith("paper-vehicle.toml")
        assert httpx.get(url, timeout=10).status_code == 200
    finally:
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and err.strip().splitlines()[-1] == "interrupted", err
