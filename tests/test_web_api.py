"""The live tuner's JSON API (``headingctl serve``), through FastAPI's TestClient.

Every endpoint answers what the command line prints for the same options; every bad
value is a 422 naming the field, its value and the range (never a 500: the TestClient
re-raises any exception the app lets through, and a hypothesis fuzz sends arbitrary
bodies); the caps and the limiters are enforced.
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import headingctl as hc
from headingctl.cli import app as cli_app
from headingctl.design import load_schedule
from headingctl.web import create_app, service
from headingctl.web.app import Limiter
from headingctl.web.service import Caps
from headingctl.web.validation import ApiError

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "examples" / "paper-vehicle.toml"
runner = CliRunner()


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app()) as c:
        yield c


def cli_json(*args: str) -> dict:
    res = runner.invoke(cli_app, list(args))
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def post_raw(client, path: str, text: str):
    return client.post(path, content=text, headers={"Content-Type": "application/json"})


def fields_of(response) -> list[str]:
    return [e["field"] for e in response.json()["detail"]]


# --- every endpoint ----------------------------------------------------------------------


def test_simulate_answers_what_simulate_json_prints(client):
    r = client.post(
        "/simulate",
        json={"speed": 4, "kp": 0.8, "yaw_rate_gain": 0.05, "target_deg": 15, "duration": 3},
    )
    assert r.status_code == 200, r.text
    api = r.json()
    cli = cli_json(
        "simulate",
        "--speed",
        "4",
        "--kp",
        "0.8",
        "--yaw-rate-gain",
        "0.05",
        "--target-deg",
        "15",
        "--duration",
        "3",
        "--json",
    )
    signals, warnings = api.pop("signals"), api.pop("warnings")
    assert api == cli  # the same keys and the same numbers, inputs included
    assert warnings == []
    # the decimated signals: at most 1000 rows, SI, every peak kept in value
    assert signals["samples"] == 3001 and signals["rows"] <= 1000
    full = hc.simulate(
        hc.Scenario(
            setup=hc.paper_setup(),
            speed=4.0,
            reference=hc.Reference.step(math.radians(15)),
            duration=3.0,
            controller=hc.CascadedP(
                kp=0.8,
                yaw_rate_gain=0.05,
                inner_gain=hc.inner_gain_critical(hc.paper_setup().actuator),
            ),
        )
    )
    for name in ("motor_current", "steering_rate", "heading"):
        peak = float(np.max(np.abs(getattr(full, name))))
        assert max(abs(v) for v in signals[name]) == pytest.approx(peak, rel=1e-5)  # 6 digits
    assert signals["units"]["heading"] == "rad" and signals["time"][-1] == pytest.approx(3.0)


def test_simulate_compare_answers_what_compare_json_prints(client):
    r = client.post("/simulate", json={"speed": 10, "kp": 0.1, "compare": True, "duration": 2})
    assert r.status_code == 200, r.text
    api = r.json()
    cli = cli_json(
        "simulate", "--speed", "10", "--kp", "0.1", "--compare", "--duration", "2", "--json"
    )
    assert len(api["runs"]) == 4
    for run in api["runs"]:
        assert run.pop("signals")["rows"] <= 1000
    api.pop("warnings")
    assert api == cli


def test_simulate_csv_is_the_file_simulate_csv_writes(client, tmp_path):
    body = {"speed": 4, "kp": 0.8, "duration": 0.5, "actuator": "motor"}
    r = client.post("/simulate.csv", json=body)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert "run-dynamic-motor-4mps.csv" in r.headers["content-disposition"]
    path = tmp_path / "run.csv"
    res = runner.invoke(
        cli_app,
        ["simulate", "--speed", "4", "--kp", "0.8", "--duration", "0.5", "--csv", str(path)],
    )
    assert res.exit_code == 0, res.output
    assert r.content == path.read_bytes()  # byte for byte: the same columns, rows, digits


def test_simulate_csv_refuses_compare(client):
    r = client.post("/simulate.csv", json={"speed": 4, "kp": 0.8, "compare": True})
    assert r.status_code == 422 and fields_of(r) == ["compare"]


def test_bound_is_the_libraries_with_the_limit_that_binds(client):
    r = client.post("/bound", json={"speed": 4, "duration": 5})
    assert r.status_code == 200, r.text
    d = r.json()
    b = hc.setup_time_optimal_bound(hc.paper_setup(), 4.0)
    assert d["time"] == pytest.approx(b.time) and d["feasible"]
    # at 4 m/s the 20° step is rate-limited: the wheel peaks far below the 35° limit
    assert d["binding"]["limits"] == ["steering rate"]
    assert d["binding"]["peak_steering_angle"] == pytest.approx(np.max(np.abs(b.steering_angle)))
    assert "10.62°/s" in d["binding"]["text"]
    assert len(d["trajectory"]["heading"]) == d["trajectory"]["rows"] <= 1000


def test_bound_names_the_angle_limit_where_it_binds(client):
    # a large step at a low speed: the wheel goes to its 35° limit
    d = client.post("/bound", json={"speed": 1.0, "target_deg": 60, "duration": 5}).json()
    assert d["feasible"] and d["binding"]["limits"] == ["steering rate", "steering angle"]
    # lifting the angle limit shortens the bound by at least a sample of the LP
    assert d["without_angle_limit"] <= d["time"] - d["dt"] / 2


def test_inner_loop_from_a_damping_or_a_value(client):
    from headingctl.control.inner import inner_gain_for

    a = hc.paper_setup().actuator
    d = client.post("/inner-loop", json={"inner_damping": 0.7}).json()
    assert d["inner_gain"] == pytest.approx(inner_gain_for(a, damping=0.7))
    assert d["damping"] == pytest.approx(0.7) and d["stable"]
    d = client.post("/inner-loop", json={}).json()
    assert d["inner_gain"] == pytest.approx(hc.inner_gain_critical(a))
    d = client.post("/inner-loop", json={"inner_gain": 200.0}).json()  # above the limit
    assert not d["stable"] and d["stable_range"][1] == pytest.approx(116.9, abs=0.05)


def test_gains_toml_is_a_schedule_simulate_reads(client, tmp_path):
    r = client.post(
        "/gains.toml",
        json={"speed": 10, "kp": 1.2114664855241253, "yaw_rate_gain": 0.21926281443730913},
    )
    assert r.status_code == 200 and "gains-10mps.toml" in r.headers["content-disposition"]
    path = tmp_path / "gains.toml"
    path.write_bytes(r.content)
    sched = load_schedule(path)
    assert sched.speeds.tolist() == [10.0] and sched.kp[0] == pytest.approx(1.2114664855241253)
    assert sched.meets_spec[0] and sched.structure == "p-yawrate"
    assert sched.time_optimal_bound[0] == pytest.approx(1.015)
    out = cli_json("simulate", "--speed", "10", "--schedule", str(path), "--json")
    assert out["inputs"]["controller"]["kp"] == pytest.approx(1.2114664855241253)
    assert out["settling_time"] == pytest.approx(sched.settling_time[0])


def test_vehicle_get_upload_and_use(client):
    start = client.get("/vehicle").json()
    assert start["id"] is None and start["source"] == "built-in paper vehicle"
    assert [p["name"] for p in start["plants"]] == list(hc.PLANTS.names())
    assert [a["name"] for a in start["actuators"]] == list(hc.ACTUATORS.names())
    assert start["identification"]["steering_limit"] == pytest.approx(math.radians(35))
    text = PAPER_TOML.read_text().replace("mass = 924.0", "mass = 1100.0")
    r = client.post("/vehicle", json={"name": "heavier.toml", "text": text})
    assert r.status_code == 200, r.text
    up = r.json()
    assert up["source"] == "heavier.toml" and up["uploaded"] and up["id"]
    assert up["identification"]["mass"] == 1100.0
    assert client.get("/vehicle", params={"vehicle": up["id"]}).json()["source"] == "heavier.toml"
    run = client.post("/simulate", json={"speed": 4, "kp": 0.8, "vehicle": up["id"]}).json()
    base = client.post("/simulate", json={"speed": 4, "kp": 0.8}).json()
    assert run["inputs"]["vehicle"] == "heavier.toml"
    assert run["settling_time"] != base["settling_time"]  # the heavier vehicle is used


def test_upload_errors_name_the_file_and_the_key(client):
    bad = PAPER_TOML.read_text().replace("mass = 924.0", "mass = 3.0")
    r = client.post("/vehicle", json={"name": "light.toml", "text": bad})
    assert r.status_code == 422 and fields_of(r) == ["text"]
    msg = r.json()["detail"][0]["msg"]
    assert msg.startswith("light.toml: [vehicle] mass = 3.0: must be a finite number in [10, ")
    r = client.post("/vehicle", json={"name": "x.toml", "text": "[vehicle\nmass = 1"})
    assert r.status_code == 422 and "x.toml: malformed TOML" in r.json()["detail"][0]["msg"]
    r = client.post("/vehicle", json={"name": "a\x00b", "text": PAPER_TOML.read_text()})
    assert r.status_code == 422 and fields_of(r) == ["name"]


def test_unknown_vehicle_id_is_named(client):
    r = client.post("/simulate", json={"speed": 4, "kp": 0.8, "vehicle": "../etc/passwd"})
    assert r.status_code == 422 and fields_of(r) == ["vehicle"]
    r = client.get("/vehicle", params={"vehicle": "nope"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "vehicle"]


def test_page_docs_and_limits(client):
    r = client.get("/")
    assert r.status_code == 200 and "live tuner" in r.text
    assert "default-src 'none'" in r.headers["content-security-policy"]
    for name in ("app.js", "style.css"):
        assert client.get(f"/static/{name}").status_code == 200
    assert client.get("/static/../app.py").status_code == 404
    assert client.get("/static/nope.js").status_code == 404
    assert client.get("/docs").status_code == 200
    spec = client.get("/openapi.json").json()
    body = spec["paths"]["/simulate"]["post"]["requestBody"]["content"]["application/json"]
    props = body["schema"]["properties"]
    assert set(props) == {f.name for f in service.SIMULATE_FIELDS}
    assert body["schema"]["additionalProperties"] is False
    assert "100000" in spec["info"]["description"]  # the caps, stated
    lim = client.get("/limits").json()
    assert lim["caps"]["steps"] == 100_000 and lim["simulate"]["max_running"] == 2


# --- bad values: 422 naming the field -----------------------------------------------------

BAD = [
    # (endpoint, raw JSON body, fields named, a fragment of the message)
    (
        "/simulate",
        '{"speed": 4, "kp": NaN}',
        ["kp"],
        "kp = nan: must be a finite number in (0, 10000] rad/rad",
    ),
    ("/simulate", '{"speed": 4, "kp": Infinity}', ["kp"], "kp = inf: must be"),
    (
        "/simulate",
        '{"speed": "4", "kp": 1}',
        ["speed"],
        'speed = "4": must be a finite number in [0.1, 100] m/s',
    ),
    ("/simulate", '{"speed": true, "kp": 1}', ["speed"], "speed = true: must be"),
    ("/simulate", '{"speed": [4], "kp": 1}', ["speed"], "speed = [4]: must be"),
    ("/simulate", '{"speed": 0, "kp": 1}', ["speed"], "speed = 0: must be"),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "yaw_rate_gain": -1}',
        ["yaw_rate_gain"],
        "yaw_rate_gain = -1: must be a finite number in [0, 10000] s",
    ),
    ("/simulate", '{"speed": 4}', ["kp"], "kp: missing"),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "kpp": 2}',
        ["kpp"],
        '"kpp": unknown field; did you mean "kp"?',
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "plant": "bicycle"}',
        ["plant"],
        'plant = "bicycle": must be one of "dynamic", "kinematic"',
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "compare": "yes"}',
        ["compare"],
        'compare = "yes": must be true or false',
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "step": 1}',
        ["step"],
        "step = 1.0: must be a finite number in [1e-06, 0.5] s (at most duration / 10",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "sample_rate": 5000}',
        ["sample_rate"],
        "at most 1 / step",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "target_deg": 0}',
        ["target_deg"],
        "target_deg = 0: must be a finite number with |x| in (0, 180] deg",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "duration": 100}',
        ["duration"],
        "at most 60 s: the web API's cap per run",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "step": 1e-5}',
        ["duration", "step"],
        "duration / step = 500000: must be at most 100000 steps per run",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "inner_gain": 1e13}',
        ["inner_gain"],
        "inner_gain = 1e+13: must be a finite number in (0, 1e+12] V/rad",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "actuator": "ideal", "inner_gain": 2}',
        ["inner_gain"],
        "the ideal actuator has no inner loop",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "compare": true, "plant": "dynamic"}',
        ["compare", "plant"],
        "compare and plant cannot be used together",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "ramp_time": 2}',
        ["ramp_time"],
        'ramp_time applies only with reference = "ramp"',
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 1, "reference": "ramp", "ramp_time": 9}',
        ["ramp_time"],
        "ramp_time = 9",
    ),
    (
        "/simulate",
        '{"speed": 4, "kp": 10000000000000000000000000000000000000000}',
        ["kp"],
        "kp = 1.000e+40 (an integer of 41 digits): must be",
    ),
    ("/simulate", "[1, 2]", ["body"], "must be a JSON object"),
    ("/simulate", '{"speed": 4,', ["body"], "body: malformed JSON"),
    ("/simulate", "", ["body"], "body: empty"),
    ("/simulate", "[" * 50_000, ["body"], "body: malformed JSON: nested too deeply"),
    ("/design", '{"speeds": []}', ["speeds"], "must be a list of 1 to 4 numbers"),
    ("/design", '{"speeds": [4, 5, 6, 7, 8]}', ["speeds"], "must be a list of 1 to 4 numbers"),
    ("/design", '{"speeds": [4, 0]}', ["speeds"], "speeds[1] = 0: must be a finite number in"),
    (
        "/design",
        '{"speeds": [4], "overshoot": 0}',
        ["overshoot"],
        "overshoot = 0.0: must be a finite number in (0, 100] %",
    ),
    (
        "/design",
        '{"speeds": [4], "samples": 2000}',
        ["samples"],
        "samples = 2000: must be a whole number in [0, 1000] (the web API's cap per design)",
    ),
    ("/design", '{"speeds": [4], "samples": 1.5}', ["samples"], "must be a whole number"),
    ("/design", '{"speeds": [4], "seed": -1}', ["seed"], "seed = -1: must be"),
    ("/design", '{"speeds": [4], "duration": 20}', ["duration"], "duration = 20"),
    ("/design", '{"speeds": [4], "structure": "pid"}', ["structure"], 'one of "p", "p-yawrate"'),
    (
        "/design",
        '{"speeds": [4], "inner_gain": 500}',
        ["inner_gain"],
        "the inner loop's stable range",
    ),
    (
        "/design",
        '{"speeds": [4], "inner_damping": 0.7, "inner_bandwidth": 50}',
        ["inner_damping", "inner_bandwidth"],
        "give at most one of",
    ),
    ("/design", '{"speeds": [4], "inner_damping": -1}', ["inner_damping"], "inner_damping = -1"),
    ("/design", '{"speeds": [4], "friction": 5}', ["friction"], "friction = 5: must be"),
    ("/bound", '{"speed": 4, "plant": 1}', ["plant"], "plant = 1: must be one of"),
    ("/bound", '{"speed": -4}', ["speed"], "speed = -4: must be"),
    ("/inner-loop", '{"inner_bandwidth": 1e9}', ["inner_bandwidth"], "inner_bandwidth = "),
    ("/gains.toml", '{"speed": 4, "kp": 0}', ["kp"], "kp = 0: must be"),
    ("/vehicle", '{"text": 5}', ["text"], "text = 5: must be a text of at most 131072"),
    ("/vehicle", '{"name": "x.toml"}', ["text"], "text: missing"),
]


@pytest.mark.parametrize(
    ("path", "text", "names", "fragment"), BAD, ids=[f"{p}:{t[:40]}" for p, t, _, _ in BAD]
)
def test_bad_values_are_422_naming_the_field(client, path, text, names, fragment):
    r = post_raw(client, path, text)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert [e["field"] for e in detail] == names
    assert any(fragment in e["msg"] for e in detail), detail
    for e in detail:
        assert e["loc"][0] == "body" and set(e) >= {"field", "value", "allowed", "msg", "type"}


def test_friction_sets_the_tires_mu_and_the_nonlinear_plant_stays_within_it(client):
    # μ in a request is the tires' friction of that run: on the nonlinear plant a 10 m/s
    # step reaches the grip at μ 0.5 (no more than μ g) and not at μ 1.2; a μ out of range
    # is a 422 naming it
    body = {"speed": 10, "kp": 1.2, "yaw_rate_gain": 0.2, "plant": "nonlinear"}
    runs = {}
    for mu in (0.5, 1.2):
        r = client.post("/simulate", json={**body, "friction": mu})
        assert r.status_code == 200, r.text
        runs[mu] = r.json()["peak_lateral_acceleration"]
    assert runs[0.5] <= 0.5 * 9.81 * 1.01 < runs[1.2]
    r = client.post("/simulate", json={**body, "friction": 5.0})
    assert r.status_code == 422 and fields_of(r) == ["friction"]


def test_oversize_bodies(client):
    big = '{"speed": 4, "kp": 1, "vehicle": "' + "x" * 70_000 + '"}'
    r = post_raw(client, "/simulate", big)
    assert r.status_code == 413 and fields_of(r) == ["body"]
    assert "above the cap of 65536 bytes" in r.json()["detail"][0]["msg"]
    # a field too long within a body the server reads: 422 naming the field
    r = client.post("/simulate", json={"speed": 4, "kp": 1, "vehicle": "x" * 1000})
    assert r.status_code == 422 and fields_of(r) == ["vehicle"]
    r = client.post("/vehicle", json={"text": "#" * 200_000})
    assert r.status_code == 422 and fields_of(r) == ["text"]
    r = client.post("/vehicle", json={"text": "#" * 300_000})
    assert r.status_code == 413


def test_a_bad_value_of_each_kind_for_every_field(client):
    """Every field of every endpoint refuses a value of the wrong kind, naming itself."""
    for path, fields in [
        ("/simulate", service.SIMULATE_FIELDS),
        ("/design", service.DESIGN_FIELDS),
        ("/bound", service.BOUND_FIELDS),
        ("/inner-loop", service.INNER_FIELDS),
        ("/gains.toml", service.GAINS_FIELDS),
        ("/vehicle", service.VEHICLE_FIELDS),
    ]:
        for f in fields:
            wrong = {"text": 3, "choice": 3, "flag": "true", "numbers": "4"}.get(f.kind, "3")
            r = client.post(path, json={f.name: wrong})
            assert r.status_code == 422, (path, f.name)
            assert f.name in fields_of(r), (path, f.name, r.json())


# --- never a 500: fuzzed bodies -----------------------------------------------------------

_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.integers(0, 12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0.0005, 50.0),
    st.text(max_size=12),
    st.sampled_from(
        [
            "dynamic",
            "kinematic",
            "motor",
            "ideal",
            "step",
            "ramp",
            "target",
            "matlab",
            "p",
            "p-yawrate",
        ]
    ),
    st.lists(st.floats(0.05, 30.0), max_size=6),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


def _bodies(fields):
    keys = [f.name for f in fields] + ["junk", "Kp", ""]
    return st.dictionaries(st.sampled_from(keys), _VALUES, max_size=8)


def _check(response, body, fields):
    assert response.status_code in (200, 422), response.text
    if response.status_code == 422:
        named = {*body, "body", "duration", "step", *(f.name for f in fields if f.required)}
        for e in response.json()["detail"]:
            assert e["field"] in named, (e, body)
            assert e["msg"]


@settings(max_examples=60, deadline=None)
@given(body=_bodies(service.SIMULATE_FIELDS))
def test_fuzzed_simulate_bodies_are_answered_or_refused(client, body):
    _check(client.post("/simulate", content=json.dumps(body)), body, service.SIMULATE_FIELDS)


@settings(max_examples=40, deadline=None)
@given(body=_bodies(service.BOUND_FIELDS + service.INNER_FIELDS + service.GAINS_FIELDS))
def test_fuzzed_bound_inner_and_gains_bodies(client, body):
    for path, fields in (
        ("/bound", service.BOUND_FIELDS),
        ("/inner-loop", service.INNER_FIELDS),
        ("/gains.toml", service.GAINS_FIELDS),
    ):
        names = {f.name for f in fields}
        sub = {k: v for k, v in body.items() if k in names or k == "junk"}
        _check(client.post(path, content=json.dumps(sub)), sub, fields)


@pytest.fixture(scope="module")
def design_client():
    """An app whose design worker only records the job (the checks before it are fuzzed)."""
    app = create_app(warm=False)
    jobs = []

    async def run(job, *, gone, timeout):
        jobs.append(job)
        return "ok", {"designs": []}, []

    app.state.worker.run = run
    with TestClient(app) as c:
        c.jobs = jobs
        yield c


@settings(max_examples=60, deadline=None)
@given(body=_bodies(service.DESIGN_FIELDS))
def test_fuzzed_design_bodies_are_checked_before_the_worker(design_client, body):
    _check(design_client.post("/design", content=json.dumps(body)), body, service.DESIGN_FIELDS)


@settings(max_examples=30, deadline=None)
@given(raw=st.binary(max_size=300))
def test_fuzzed_raw_bytes(client, raw):
    r = client.post("/simulate", content=raw, headers={"Content-Type": "application/json"})
    assert r.status_code in (200, 422)


def test_fuzzed_vehicle_files_with_a_seed(client):
    """Seeded mutations of the paper's file: each is a vehicle or a 422 on ``text``."""
    rng = np.random.default_rng(7)
    lines = PAPER_TOML.read_text().splitlines()
    junk = ["nan", "inf", "-1", "1e400", '"x"', "[1, 2]", "true", "{}", "0", "1e-30", "= 3"]
    for _ in range(40):
        mutated = list(lines)
        for _ in range(int(rng.integers(1, 4))):
            k = int(rng.integers(len(mutated)))
            if "=" in mutated[k] and not mutated[k].lstrip().startswith("#"):
                key = mutated[k].split("=")[0]
                mutated[k] = f"{key}= {junk[int(rng.integers(len(junk)))]}"
            else:
                del mutated[k]
        r = client.post("/vehicle", json={"name": "m.toml", "text": "\n".join(mutated)})
        assert r.status_code in (200, 422), r.text
        if r.status_code == 422:
            assert fields_of(r) == ["text"] and r.json()["detail"][0]["msg"].startswith("m.toml")


# --- caps and limiters --------------------------------------------------------------------


def test_limiter_runs_n_queues_m_and_refuses_the_rest():
    async def scenario():
        lim = Limiter("simulations", running=1, waiting=1)
        release = asyncio.Event()
        order = []

        async def job(name):
            async with lim.slot():
                order.append(name)
                await release.wait()

        a = asyncio.create_task(job("a"))
        await asyncio.sleep(0)
        b = asyncio.create_task(job("b"))
        await asyncio.sleep(0)
        assert (lim.running, lim.waiting) == (1, 1)
        with pytest.raises(ApiError) as e:
            async with lim.slot():
                pass
        assert e.value.status == 429 and e.value.headers == {"Retry-After": "1"}
        release.set()
        await asyncio.gather(a, b)
        return order, lim.status()

    order, status = asyncio.run(scenario())
    assert order == ["a", "b"] and status["refused"] == 1 and status["running"] == 0


def test_simulations_beyond_the_cap_get_429(monkeypatch):
    """One simulation computes, none may wait: a second request meanwhile is refused."""
    app = create_app(caps=Caps(simulate_running=1, simulate_waiting=0), warm=False)
    entered, release = threading.Event(), threading.Event()
    real = service.simulate_doc

    def slow(*args, **kw):
        entered.set()
        release.wait(30)
        return real(*args, **kw)

    monkeypatch.setattr(service, "simulate_doc", slow)
    with TestClient(app) as c:
        first = {}
        t = threading.Thread(
            target=lambda: first.setdefault("r", c.post("/simulate", json={"speed": 4, "kp": 0.8}))
        )
        t.start()
        assert entered.wait(30)
        r = c.post("/simulate", json={"speed": 4, "kp": 0.9})
        release.set()
        t.join(30)
        assert r.status_code == 429 and r.headers["retry-after"] == "1"
        assert "busy: 1 simulations running" in r.json()["detail"][0]["msg"]
        assert first["r"].status_code == 200
        assert c.get("/limits").json()["simulate"]["refused"] == 1


def test_designs_beyond_one_running_and_one_waiting_get_429():
    app = create_app(warm=False)
    release = threading.Event()
    started = []

    async def run(job, *, gone, timeout):
        started.append(job["speeds"])
        while not release.is_set():
            await asyncio.sleep(0.01)
        return "ok", {"designs": [], "inner_loop": {}, "inputs": {}}, []

    app.state.worker.run = run
    with TestClient(app) as c:
        out = {}
        threads = [
            threading.Thread(
                target=lambda k=k: out.setdefault(k, c.post("/design", json={"speeds": [4 + k]}))
            )
            for k in range(2)
        ]
        for t in threads:
            t.start()
            time.sleep(0.3)  # the first runs, the second waits
        r = c.post("/design", json={"speeds": [9]})
        release.set()
        for t in threads:
            t.join(30)
        assert r.status_code == 429 and "busy: 1 designs running and 1 waiting" in r.text
        assert out[0].status_code == 200 and out[1].status_code == 200
        assert started == [[4.0], [5.0]]


def test_design_answers_what_design_json_prints(client):
    r = client.post("/design", json={"speeds": [10], "samples": 20})
    assert r.status_code == 200, r.text
    api = r.json()
    api.pop("warnings")
    # without a friction coefficient the API designs on the linear plant, as --friction none
    cli = cli_json("design", "--speeds", "10", "--samples", "20", "--friction", "none", "--json")
    assert api == cli


def test_a_designs_friction_is_its_spec_and_none_without_it():
    from headingctl.paper import paper_setup

    setup = paper_setup()
    assert service.design_job(setup, {"speeds": [4], "friction": 0.8})["spec"]["friction"] == 0.8
    assert service.design_job(setup, {"speeds": [4]})["spec"]["friction"] is None


def test_design_refusal_from_the_worker_names_the_field(client):
    # the 20° step cannot settle within 0.5 s at 0.5 m/s, whatever the controller
    r = client.post("/design", json={"speeds": [0.5], "duration": 0.5})
    assert r.status_code == 422 and fields_of(r) == ["speeds"], r.text
    assert "can settle within the 0.5 s run" in r.json()["detail"][0]["msg"]


# --- the package ----------------------------------------------------------------------------


def test_import_headingctl_does_not_import_the_web_framework():
    code = (
        "import sys, headingctl, headingctl.cli, headingctl.web, headingctl.web.worker; "
        "bad = [m for m in ('fastapi', 'starlette', 'uvicorn') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(ROOT / "src"), "PATH": "/usr/bin:/bin"},
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_page_is_package_data_of_the_package(tmp_path):
    """``pip install .`` ships the page: setuptools' build step copies it into the package.

    ``build_py`` is the step of a wheel build that lays out the package's files (modules and
    package data); it runs on a copy of the project, so nothing is written in the checkout.
    """
    import shutil

    pytest.importorskip("setuptools")
    project = tmp_path / "project"
    shutil.copytree(
        ROOT / "src", project / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
    )
    shutil.copy(ROOT / "pyproject.toml", project)
    shutil.copy(ROOT / "README.md", project)
    res = subprocess.run(
        [
            sys.executable,
            "-c",
            "import setuptools; setuptools.setup()",
            "build_py",
            "--build-lib",
            str(tmp_path / "lib"),
        ],
        cwd=project,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    for f in ("index.html", "app.js", "style.css"):
        assert (tmp_path / "lib" / "headingctl" / "web" / "static" / f).is_file()


def test_a_design_is_cancelled_when_its_client_goes_away():
    """A real server and worker: the client hangs up mid-design; the worker is killed."""
    import os
    import socket
    from urllib.parse import urlsplit

    import httpx

    from headingctl.web.server import background

    # long enough not to end by itself before the hang-up: 4 speeds, robust, 1000 samples
    body = json.dumps({"speeds": [4, 8, 12, 16], "robust": True, "samples": 1000}).encode()
    with background(create_app(warm=False)) as url:
        u = urlsplit(url)
        s = socket.create_connection((u.hostname, u.port))
        s.sendall(
            b"POST /design HTTP/1.1\r\nHost: %s\r\nContent-Type: application/json\r\n"
            b"Content-Length: %d\r\n\r\n%s" % (u.netloc.encode(), len(body), body)
        )
        t0 = time.monotonic()
        while True:  # until the worker has the job
            lim = httpx.get(url + "/limits").json()
            if lim["design"]["running"] == 1 and lim["last_design_pid"]:
                break
            assert time.monotonic() - t0 < 60, lim
            time.sleep(0.02)
        pid = lim["last_design_pid"]
        os.kill(pid, 0)  # the worker runs
        s.close()
        closed = time.monotonic()
        while True:
            lim = httpx.get(url + "/limits").json()
            if lim["designs_cancelled"] == 1 and lim["design"]["running"] == 0:
                break
            assert time.monotonic() - closed < 5, lim
            time.sleep(0.01)
        noticed = time.monotonic() - closed
        assert lim["design_worker_pid"] is None
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # killed and reaped
        print(f"design cancelled {noticed * 1e3:.0f} ms after the client went away")
        assert noticed < 1.0  # polled every 50 ms
        # the server goes on: a simulation is answered at once
        assert httpx.post(url + "/simulate", json={"speed": 4, "kp": 0.8}).status_code == 200


def test_an_upload_opens_no_file_and_writes_none(client, monkeypatch):
    """The text is parsed in memory: no file is opened while an upload is checked, even one
    whose name is a path (the name is only a label for messages)."""
    import builtins
    import io
    import os

    text = PAPER_TOML.read_text()
    opened = []

    def refuse(*args, **kw):
        opened.append(args[0] if args else kw)
        raise AssertionError(f"a file was opened: {args[:1]}")

    for owner, name in ((builtins, "open"), (io, "open"), (os, "open")):
        monkeypatch.setattr(owner, name, refuse)
    r = client.post("/vehicle", json={"name": "/etc/passwd", "text": text})
    bad = client.post("/vehicle", json={"name": "/etc/shadow", "text": text + "\nmass = 3"})
    monkeypatch.undo()
    assert opened == []
    assert r.status_code == 200 and r.json()["source"] == "/etc/passwd"
    assert bad.status_code == 422 and bad.json()["detail"][0]["msg"].startswith("/etc/shadow: ")
