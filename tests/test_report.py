"""`headingctl reproduce`: the report builds, every claim is judged, and every computed value
comes from the library."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from headingctl.cli import app
from headingctl.design import design_at
from headingctl.numfmt import gain, number
from headingctl.paper import paper_setup
from headingctl.paramfile import load_setup
from headingctl.params import Vehicle
from headingctl.report import PAPER, VERDICTS, reproduce
from headingctl.report.claims import PARTS, tolerance_text
from headingctl.report.html import MANIFEST, results_document, write_reproduction
from headingctl.report.reproduce import differs_from_paper

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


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
        assert set(c) >= {
            "id",
            "section",
            "claim",
            "paper_value",
            "computed_value",
            "verdict",
            "note",
        }
        assert c["verdict"] in VERDICTS
        assert c["location"], c["id"]
        if c["verdict"] == "differs":
            assert c["note"], f"{c['id']} differs without an explanation"
    ids = {c["id"] for c in claims}
    required = {
        "gear-ratio",
        "eq20-numerator",
        "table2-mass",
        "table2-lf",
        "table2-yaw_inertia",
        "hewson",
        "table4-vl_front",
        "table4-kus-vertical-load",
        "eq25-ar2",
        "char-eq-s",
        "zeta-for-2pct",
        "settling-4",
        "fig7-dyn-ideal",
        "time-to-steer-20",
        "kp-falls-with-speed",
    }
    assert required <= ids


def test_eq25_is_found_to_hold_at_5_m_per_s(rep):
    c = next(c for c in rep.claims if c.id == "eq25-ar2")
    assert c.verdict == "differs" and "V = 5.000 m/s" in c.note


@pytest.fixture(scope="module")
def heavy_rep():
    """Another vehicle body (heavier, more yaw inertia) with the paper's tires and motor."""
    s = paper_setup()
    heavy = replace(
        s,
        vehicle=Vehicle(mass=1100.0, yaw_inertia=900.0, lf=1.2, lr=0.73),
        source="heavier test vehicle",
    )
    return reproduce(heavy)


def test_computed_values_follow_the_inputs_and_paper_values_do_not(rep, heavy_rep):
    # A heavier vehicle with more yaw inertia changes every vehicle-dependent computed value,
    # while the paper's values (quoted in PAPER) stay as printed.
    other = {c.id: c for c in heavy_rep.claims}
    base = {c.id: c for c in rep.claims}
    for cid in (
        "eq25-ar1",
        "eq25-ar2",
        "char-eq-s",
        "table4-vl_front",
        "settling-4",
        "fig7-dyn-motor",
    ):
        assert other[cid].computed_value != base[cid].computed_value, cid
        assert other[cid].paper_value == base[cid].paper_value


def test_claims_about_another_vehicle_are_not_applicable(rep, heavy_rep, tmp_path):
    assert rep.differs_from_paper == () and heavy_rep.differs_from_paper == ("vehicle",)
    assert not any(c.verdict == "not applicable" for c in rep.claims)
    for c in heavy_rep.claims:
        assert set(c.depends_on) <= set(PARTS)
        # n/a exactly where the claim depends on the vehicle body; the motor's claims are
        # still about the paper's motor, and judged
        assert (c.verdict == "not applicable") == ("vehicle" in c.depends_on), c.id
    by_id = {c.id: c for c in heavy_rep.claims}
    for cid in ("settling-4", "eq25-ar2", "table2-mass", "fig7-dyn-motor", "kp-falls-with-speed"):
        assert by_id[cid].verdict == "not applicable", cid
        assert "V = 5.000 m/s" not in by_id[cid].note  # no "where it would hold" for it
    for cid in ("gear-ratio", "eq20-numerator", "time-to-steer-20", "zeta-for-2pct"):
        assert by_id[cid].verdict == {c.id: c for c in rep.claims}[cid].verdict, cid
    # the report says which vehicle it is about, in the page and in results.json
    write_reproduction(heavy_rep, tmp_path)
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["vehicle"] == {
        "source": "heavier test vehicle",
        "paper_vehicle": False,
        "differs_from_paper": ["vehicle"],
        "not_applicable": doc["claims_summary"]["not applicable"],
    }
    assert doc["claims_summary"]["not applicable"] > 20
    assert all("depends_on" in c for c in doc["claims"])
    page = (tmp_path / "report.html").read_text()
    assert "<b>heavier test vehicle</b>, <b>not the paper's vehicle</b>" in page
    built_doc = results_document(rep)
    assert built_doc["vehicle"]["paper_vehicle"] is True


@pytest.mark.parametrize("name", ["paper-vehicle.toml", "paper-vehicle-corner-masses.toml"])
def test_the_paper_vehicle_from_a_file_is_the_paper_vehicle(name):
    # the corner-mass file identifies lf = 1.3138 m, lr = 0.6162 m: Table 2's 1.31 and 0.62
    # as printed, so the paper's claims apply to it
    setup = load_setup(EXAMPLES / name)
    assert differs_from_paper(setup) == ()
    assert differs_from_paper(replace(setup, actuator=replace(setup.actuator, resistance=0.3))) == (
        "actuator",
    )
    # the paper gives no friction and its models read none: another μ is still its vehicle
    assert differs_from_paper(replace(setup, tires=replace(setup.tires, friction=0.5))) == ()
    assert differs_from_paper(replace(setup, tires=replace(setup.tires, tires_per_axle=1))) == (
        "tires",
    )


def test_report_gain_design_is_what_design_finds(rep, built):
    # one program, one answer: the report's gains are design --structure p's
    for row in rep.gain_scan:
        d = design_at(paper_setup(), row.speed, structure="p")
        assert (row.best_kp, row.settling_time, row.overshoot_percent) == (
            d.kp,
            d.settling_time,
            d.overshoot_percent,
        )
        assert row.meets_spec and row.time_optimal_bound == d.time_optimal_bound
    claims = {c.id: c for c in rep.claims}
    assert claims["kp-falls-with-speed"].computed_value == ", ".join(
        gain(r.best_kp) for r in rep.gain_scan
    )
    note = claims["settling-4"].note
    assert "no proportional gain reaches 2 s" not in note
    assert f"K_p = {gain(rep.gain_scan[0].best_kp)}" in note
    # and the command-line design prints the same figures as results.json
    res = CliRunner().invoke(
        app,
        [
            "design",
            "--speeds",
            "4",
            "--structure",
            "p",
            "--samples",
            "0",
            "--friction",
            "none",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)["designs"][0]
    scan = json.loads((built / "results.json").read_text())["gain_scan"][0]
    assert (d["kp"], d["settling_time"], d["overshoot_percent"]) == (
        scan["best_kp"],
        scan["settling_time"],
        scan["overshoot_percent"],
    )


def test_report_prints_no_rounding_noise_and_no_unit_dash(built):
    page = (built / "report.html").read_text()
    page = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", page)
    # an exponent below -5 in a table cell is noise of a zero (6.304e-11 % overshoot);
    # the parameters' SI column (8.23e-05 H) is above it
    assert not re.search(r"<td>-?\d(\.\d+)?e-(0[6-9]|[1-9]\d)</td>", page)
    assert not re.search(r"within [^<]*[0-9] -<", page)
    assert tolerance_text(atol=0.005, unit="-") == "within 0.005"
    assert tolerance_text(rtol=0.05, atol=0.1, unit="deg") == "within 5 % or 0.1 deg"
    assert number(6.304e-11, scale=100.0) == "0" and number(-3.8e-7, scale=20.0) == "0"
    assert number(0.013, scale=20.0) == "0.013"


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
    assert "claims" in res.stdout
    assert "reproduce" not in res.stderr  # a progress bar on a terminal only (not here)


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium not installed")
def test_report_renders_in_headless_chromium_without_console_errors(built, tmp_path):
    shot = tmp_path / "shot.png"
    proc = subprocess.run(
        [
            "chromium",
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--enable-logging=stderr",
            "--v=0",
            "--window-size=1280,1000",
            f"--screenshot={shot}",
            (built / "report.html").as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert shot.exists() and shot.stat().st_size > 10_000
    assert not re.search(r"CONSOLE.*(error|uncaught)", proc.stderr, re.IGNORECASE), proc.stderr


def test_the_report_states_each_deployment_effects_size_on_the_papers_cases(rep, built):
    # the section and its numbers come from simulate_deployed on the paper's cases at 100 Hz
    from headingctl.analysis.metrics import step_metrics
    from headingctl.control import CascadedP
    from headingctl.control.deployment import Deployment
    from headingctl.paper import PAPER_SPEEDS
    from headingctl.report.deployed import EFFECTS, RATE
    from headingctl.report.reproduce import HORIZON
    from headingctl.sim import Scenario
    from headingctl.sim.deployed import simulate_deployed

    doc = json.loads((built / "results.json").read_text())["deployment"]
    assert [(e["speed"], e["effect"]) for e in doc] == [
        (v, label) for v, _ in PAPER_SPEEDS for label in EFFECTS
    ]
    by = {(e["speed"], e["effect"]): e for e in doc}
    # one sample of delay at 10 m/s, recomputed here
    e = by[(10.0, "1 sample of delay")]
    sc = Scenario(
        setup=paper_setup(),
        speed=10.0,
        duration=HORIZON[10.0],
        sample_rate=RATE,
        controller=CascadedP(kp=e["kp"], inner_gain=rep.inner_gain),
    )
    ideal = step_metrics(simulate_deployed(sc, Deployment()))
    late = step_metrics(simulate_deployed(sc, Deployment(delay_samples=1)))
    assert e["settling_time"] == late.settling_time
    assert e["settling_change"] == late.settling_time - ideal.settling_time != 0.0
    # the paper's P reads no yaw rate: gyro noise changes nothing; heading noise does
    for v, _ in PAPER_SPEEDS:
        assert by[(v, "gyro noise 0.1 °/s rms")]["max_heading_difference"] == 0.0
        assert by[(v, "heading noise 0.1° rms")]["max_heading_difference"] > 0.0
        assert 0.0 < by[(v, "12-bit motor encoder")]["max_heading_difference"] < 1e-5
    page = (built / "report.html").read_text()
    assert "9. The controller as deployed" in page
    assert "1 sample of delay: overshoot changes by at most" in page
    assert "gyro noise 0.1 °/s rms: no change at all" in page
