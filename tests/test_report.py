"""`headingctl reproduce`: the report builds, every claim is judged, and every computed value
comes from the library."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from headingctl.cli import app
from headingctl.paper import paper_setup
from headingctl.params import Vehicle
from headingctl.report import PAPER, VERDICTS, reproduce
from headingctl.report.html import MANIFEST, write_reproduction


@pytest.fixture(scope="module")
def rep():
    return reproduce(paper_setup())


@pytest.fixture(scope="module")
def built(rep, tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    write_reproduction(rep, out)
    return out


def test_report_and_results_build(built):
    for name in ["report.html", "results.json", *(f"fig{n}.png" for n in range(6, 12))]:
        assert (built / name).stat().st_size > 1000, name
    doc = json.loads((built / "results.json").read_text())
    assert doc["versions"]["headingctl"]
    assert {"numpy", "scipy", "numba"} <= set(doc["versions"])
    assert doc["inputs"]["setup"]["vehicle"]["mass"] == 924.0
    assert len(doc["simulations"]) == 12
    for sim in doc["simulations"]:
        assert (built / sim["trace"]).exists()


def test_every_claim_has_a_verdict_and_the_required_ones_are_there(built):
    claims = json.loads((built / "results.json").read_text())["claims"]
    assert len(claims) >= 15
    for c in claims:
        assert set(c) >= {"id", "section", "claim", "paper_value", "computed_value", "verdict",
                          "note"}
        assert c["verdict"] in VERDICTS
        assert c["location"], c["id"]
        if c["verdict"] == "differs":
            assert c["note"], f"{c['id']} differs without an explanation"
    ids = {c["id"] for c in claims}
    required = {"gear-ratio", "eq20-numerator", "table2-mass", "table2-lf", "table2-yaw_inertia",
                "hewson", "table4-vl_front", "table4-kus-vertical-load", "eq25-ar2",
                "char-eq-s", "zeta-for-2pct", "settling-4", "fig7-dyn-ideal",
                "time-to-steer-20", "kp-falls-with-speed"}
    assert required <= ids


def test_eq25_is_found_to_hold_at_5_m_per_s(rep):
    c = next(c for c in rep.claims if c.id == "eq25-ar2")
    assert c.verdict == "differs" and "V = 5.000 m/s" in c.note


def test_computed_values_follow_the_inputs_and_paper_values_do_not(rep):
    # A heavier vehicle with more yaw inertia changes every vehicle-dependent computed value,
    # while the paper's values (quoted in PAPER) stay as printed.
    s = paper_setup()
    heavy = replace(s, vehicle=Vehicle(mass=1100.0, yaw_inertia=900.0, lf=1.2, lr=0.73),
                    source="heavier test vehicle")
    other = {c.id: c for c in reproduce(heavy).claims}
    base = {c.id: c for c in rep.claims}
    for cid in ("eq25-ar1", "eq25-ar2", "char-eq-s", "table4-vl_front", "settling-4",
                "fig7-dyn-motor"):
        assert other[cid].computed_value != base[cid].computed_value, cid
        assert other[cid].paper_value == base[cid].paper_value
    # without corner masses in the input, the identification claims cannot be checked
    assert other["table2-mass"].verdict == "cannot check"


def test_paper_values_each_carry_their_location():
    for key, (value, where) in PAPER.items():
        assert isinstance(value, float) and where, key


def test_report_is_self_contained(built):
    page = (built / "report.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)
    assert "<script" not in page
    assert page.count("data:image/png;base64,") == 6


def test_rerun_replaces_its_own_files_but_refuses_foreign_ones(rep, tmp_path):
    out = tmp_path / "r"
    write_reproduction(rep, out)
    assert (out / MANIFEST).exists()
    write_reproduction(rep, out)  # its own files: replaced without asking
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "report.html").write_text("my notes")
    with pytest.raises(Exception, match="not written by headingctl"):
        write_reproduction(rep, foreign)
    assert (foreign / "report.html").read_text() == "my notes"


def test_cli_reproduce_writes_the_report(tmp_path):
    out = tmp_path / "cli"
    res = CliRunner().invoke(app, ["reproduce", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "report.html").exists()
    assert "claims" in res.stdout and "reproduce" in res.stderr  # progress on stderr


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium not installed")
def test_report_renders_in_headless_chromium_without_console_errors(built, tmp_path):
    shot = tmp_path / "shot.png"
    proc = subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr",
         "--v=0", "--window-size=1280,1000", f"--screenshot={shot}",
         (built / "report.html").as_uri()],
        capture_output=True, text=True, timeout=120, check=False)
    assert shot.exists() and shot.stat().st_size > 10_000
    assert not re.search(r"CONSOLE.*(error|uncaught)", proc.stderr, re.IGNORECASE), proc.stderr
