"""A digital controller sampled too slowly for its inner loop is warned about, and the
simulate plot says the controller is digital and at what rate."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from headingctl.cli import main
from headingctl.control.inner import (
    SAMPLING_MULTIPLE,
    inner_bandwidth,
    inner_damping,
    inner_gain_critical,
    inner_gain_for,
    inner_loop_report,
    sampled_inner_damping,
    warn_inner_loop,
)
from headingctl.paper import paper_setup

ACT = paper_setup().actuator
KA = inner_gain_for(ACT, bandwidth=172.0)  # the inner loop: 172 rad/s


def _warnings(**kw: float) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warn_inner_loop(ACT, KA, **kw)
    return [str(w.message) for w in caught]


def test_fifty_hertz_against_a_172_rad_s_inner_loop_is_warned_about():
    msgs = _warnings(sample_rate=50.0)
    assert len(msgs) == 1
    m = msgs[0]
    assert "50 Hz" in m and "172 rad/s" in m and f"{SAMPLING_MULTIPLE:g} ×" in m
    # the rate it asks for: ω_s = 20 ω_b
    assert f"{SAMPLING_MULTIPLE * 172.0 / (2 * math.pi):.4g} Hz" in m
    assert "\n" not in m


def test_the_threshold_is_twenty_times_the_bandwidth():
    wb = inner_bandwidth(ACT, KA)
    f_min = SAMPLING_MULTIPLE * wb / (2 * math.pi)
    assert _warnings(sample_rate=f_min * 0.99)
    assert not _warnings(sample_rate=f_min * 1.01)
    assert not _warnings()  # continuous: nothing to say


def test_sampled_inner_loop_tends_to_the_continuous_one():
    # as T → 0 the slowest sampled pole tends to z = e^{sT} of the slowest continuous pole
    # s, with ln(z)/T = s (1 + O(|s| T)) (the hold's half-sample delay): so ln|z|/T → Re s
    # and the damping → the continuous loop's, to within a few |s| T
    poles = np.array(inner_loop_report(ACT, KA).poles)
    s = poles[np.argmax(poles.real)]
    f = 1e5
    tol = 2 * abs(s) / f
    r, zeta = sampled_inner_damping(ACT, KA, f)
    assert math.log(r) * f == pytest.approx(s.real, rel=tol)
    assert zeta == pytest.approx(inner_damping(ACT, KA), rel=tol)
    # at 50 Hz the loop rings: far less damped than designed
    assert sampled_inner_damping(ACT, KA, 50.0)[1] < 0.5 * inner_damping(ACT, KA)


def test_cli_warns_once_and_titles_the_plot_digital(tmp_path, capsys, monkeypatch):
    import headingctl.plots as plots

    titles = []
    real = plots.plot_responses

    def spy(results, **kw):
        titles.append(kw.get("title", ""))
        return real(results, **kw)

    monkeypatch.setattr(plots, "plot_responses", spy)
    png = tmp_path / "d.png"
    assert (
        main(
            [
                "simulate",
                "--speed",
                "4",
                "--kp",
                "0.8",
                "--inner-gain",
                f"{KA:.6g}",
                "--sample-rate",
                "50",
                "--plot",
                str(png),
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert err.count("too slow for the inner loop") == 1
    assert titles[-1].endswith("digital, 50 Hz")
    assert main(["simulate", "--speed", "4", "--kp", "0.8", "--plot", str(png), "--overwrite"]) == 0
    assert "too slow" not in capsys.readouterr().err
    assert titles[-1].endswith("continuous")
    # the default inner gain (critical damping, 70 rad/s) at 1 kHz: fast enough
    assert inner_bandwidth(ACT, inner_gain_critical(ACT)) * SAMPLING_MULTIPLE < 2 * math.pi * 1e3
    assert main(["simulate", "--speed", "4", "--kp", "0.8", "--sample-rate", "1000"]) == 0
    assert "too slow" not in capsys.readouterr().err
