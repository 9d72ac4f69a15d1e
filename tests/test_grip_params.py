"""Issue 18's parameters: friction, tire model, CG height and track width.

The records (:class:`~headingctl.params.Tires`, :class:`~headingctl.params.Vehicle`), their
ranges and the checks of the body as a whole; :class:`~headingctl.params.LoopParams`
carrying ``friction`` and ``cg_height`` per scenario from a set-up and from overrides; a
sweep over ``friction``; the template. The parameter-file errors are in
``test_bad_input.py``, the identify figures in ``test_identify.py``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib

import numpy as np
import pyarrow.parquet as pq
import pytest

from headingctl import ranges
from headingctl.errors import ParameterError, ParameterFileError
from headingctl.models.tires import ROAD_SURFACES, TIRE_MODELS, Fiala, Linear, MagicFormula
from headingctl.paper import CORNER_MASSES, WHEELBASE, paper_setup, paper_vehicle
from headingctl.paramfile import TEMPLATE, parse_setup
from headingctl.params import LoopParams, Setup, Tires, Vehicle
from headingctl.ranges import RangeError
from headingctl.sweep import PARAM_FIELDS, SWEEPABLE, UNITS, load_config, plan, run_sweep

PAPER = paper_setup()


def _vehicle(**kw) -> Vehicle:
    return dataclasses.replace(paper_vehicle(), **kw)


def _setup(*, friction: float = 0.9, model=None, **vehicle) -> Setup:
    tires = dataclasses.replace(PAPER.tires, friction=friction, model=model or Fiala())
    return dataclasses.replace(PAPER, vehicle=_vehicle(**vehicle), tires=tires)


# ------------------------------------------------------------------------- the records


def test_the_default_tires_are_fiala_on_dry_asphalt():
    # Tires' default μ is the nominal dry-asphalt value of the table the template prints
    assert PAPER.tires.model == Fiala()
    assert PAPER.tires.friction == ROAD_SURFACES["dry-asphalt"].nominal == 0.9
    # a vehicle without the new fields has neither
    assert PAPER.vehicle.cg_height is None and PAPER.vehicle.width is None


@pytest.mark.parametrize("mu", [0.05, 0.1, 0.9, 1.7, 2.0])
def test_friction_from_ice_to_racing_slicks_is_accepted(mu):
    assert _setup(friction=mu).tires.friction == mu


def test_every_road_surface_of_the_table_is_a_valid_friction():
    for surface in ROAD_SURFACES.values():
        for mu in (surface.low, surface.nominal, surface.high):
            assert ranges.FRICTION.contains(mu), surface


@pytest.mark.parametrize("mu", [0.0, 0.049, 2.01, -0.9, math.nan, math.inf, "0.9", True])
def test_friction_out_of_range_is_refused_naming_the_field(mu):
    with pytest.raises(
        RangeError,
        match=r"^Tires\.friction = .*: must be a finite number "
        r"in \[0\.05, 2\]$",
    ) as info:
        _setup(friction=mu)
    assert info.value.field == "Tires.friction"


@pytest.mark.parametrize("model", ["fiala", Fiala, None, 1.0])
def test_the_tire_model_must_be_a_tire_model_record(model):
    with pytest.raises(
        ParameterError,
        match=r"^Tires\.model = .*: must be a tire-model record "
        r"of headingctl\.models\.tires, one of Linear\(\), Fiala\(\), "
        r"MagicFormula\(\)$",
    ):
        Tires(hewson=PAPER.tires.hewson, model=model)


@pytest.mark.parametrize("model", [Linear(), Fiala(), MagicFormula(shape=1.6, curvature=-0.4)])
def test_every_registered_tire_model_is_a_valid_tire_model(model):
    assert _setup(model=model).tires.model == model


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("cg_height", 0.0),
        ("cg_height", 0.009),
        ("cg_height", 5.01),
        ("cg_height", -0.5),
        ("cg_height", math.nan),
        ("width", 0.049),
        ("width", 5.01),
        ("width", math.inf),
    ],
)
def test_cg_height_and_width_out_of_range_are_refused_naming_the_field(field, value):
    with pytest.raises(RangeError, match=rf"^Vehicle\.{field} = .*: must be a finite number"):
        _vehicle(**{field: value})


def test_a_cg_above_the_wheelbase_is_no_vehicle():
    wb = PAPER.vehicle.wheelbase
    assert _vehicle(cg_height=wb).cg_height == wb  # h / l = 1: the edge
    with pytest.raises(RangeError) as info:
        _vehicle(cg_height=1.01 * wb)
    assert info.value.field == "Vehicle.cg_height"
    assert "gives a CG height over wheelbase cg_height / (lf + lr) of 1.01, outside [0, 1]" in str(
        info.value
    )
    # a truck's CG is allowed (h / l about 0.3), and a short wheelbase is blamed for it
    _vehicle(cg_height=2.0, lf=3.0, lr=3.0, yaw_inertia=9 * 924.0)
    with pytest.raises(
        RangeError,
        match=r"^Vehicle\.lf = 0\.2: gives a CG height over "
        r"wheelbase",
    ):
        _vehicle(cg_height=0.5, lf=0.2, lr=0.2, yaw_inertia=0.04 * 924.0)


def test_a_vehicle_narrower_than_its_static_stability_allows_is_refused():
    # t / (2 h) >= 0.15: 0.3 m of track under a CG at 1 m tips over at 0.15 g
    assert _vehicle(cg_height=1.0, width=0.3).width == 0.3
    with pytest.raises(RangeError) as info:
        _vehicle(cg_height=1.0, width=0.29)
    assert info.value.field == "Vehicle.width"
    assert "static stability factor width / (2 cg_height) of 0.145, outside [0.15, inf)" in str(
        info.value
    )
    # a CG raised far above a car's track: the CG height is the one that departs
    with pytest.raises(RangeError, match=r"^Vehicle\.cg_height = 1\.9"):
        _vehicle(cg_height=1.9, width=0.5)
    # without a CG height, any width in range is accepted
    assert _vehicle(width=0.05).width == 0.05


def test_corner_masses_carry_cg_height_and_width():
    v = Vehicle.from_corner_masses(CORNER_MASSES, wheelbase=WHEELBASE, cg_height=0.55, width=1.3)
    assert (v.cg_height, v.width) == (0.55, 1.3)
    with pytest.raises(RangeError, match=r"^Vehicle\.cg_height = 2\.5: gives a CG height"):
        Vehicle.from_corner_masses(CORNER_MASSES, wheelbase=WHEELBASE, cg_height=2.5)


def test_the_setup_summary_names_the_tire_model_and_friction():
    text = repr(_setup(friction=0.6, model=MagicFormula()))
    assert (
        "hewson tires: C_f 1.326e+05 N/rad, C_r 1.326e+05 N/rad per axle, magic-formula, "
        "μ 0.6;" in text
    )


# --------------------------------------------------------------------------- LoopParams


def test_loop_params_take_friction_and_cg_height_from_the_setup():
    s = _setup(friction=0.6, cg_height=0.55)
    p = LoopParams.from_setup(s, [4.0, 10.0, 20.0])
    np.testing.assert_array_equal(p.friction, [0.6, 0.6, 0.6])
    np.testing.assert_array_equal(p.cg_height, [0.55, 0.55, 0.55])
    # no CG height: 0, no load transfer
    q = LoopParams.from_setup(PAPER, [4.0, 10.0])
    np.testing.assert_array_equal(q.friction, [0.9, 0.9])
    np.testing.assert_array_equal(q.cg_height, [0.0, 0.0])


def test_loop_params_take_friction_and_cg_height_as_overrides():
    p = LoopParams.from_setup(
        _setup(friction=0.6, cg_height=0.55),
        [4.0, 10.0],
        friction=np.array([0.2, 1.1]),
        cg_height=0.0,
    )
    np.testing.assert_array_equal(p.friction, [0.2, 1.1])
    np.testing.assert_array_equal(p.cg_height, [0.0, 0.0])
    # build, from the bicycle and actuator alone: the records' defaults (Tires' μ 0.9, and
    # no CG height), or overrides
    b = LoopParams.build(PAPER.bicycle, PAPER.actuator, [4.0])
    assert (b.friction[0], b.cg_height[0]) == (0.9, 0.0)
    c = LoopParams.build(
        PAPER.bicycle, PAPER.actuator, [4.0, 5.0], friction=0.3, cg_height=[0.4, 0.5]
    )
    np.testing.assert_array_equal(c.friction, [0.3, 0.3])
    np.testing.assert_array_equal(c.cg_height, [0.4, 0.5])
    # and take keeps them with their scenarios
    t = c.take(np.array([1]))
    assert (t.friction[0], t.cg_height[0]) == (0.3, 0.5)


@pytest.mark.parametrize(
    ("override", "field", "index", "allowed"),
    [
        ({"friction": [0.9, 0.01]}, "friction", 1, "a finite number in [0.05, 2]"),
        ({"friction": [3.0, 0.9]}, "friction", 0, "a finite number in [0.05, 2]"),
        ({"cg_height": [0.0, -0.1]}, "cg_height", 1, "a finite number in [0, 5] m"),
        ({"cg_height": [0.5, 2.5]}, "cg_height", 1, "a CG height over wheelbase"),
    ],
)
def test_loop_params_check_friction_and_cg_height_per_scenario(override, field, index, allowed):
    with pytest.raises(RangeError) as info:
        LoopParams.from_setup(PAPER, [4.0, 10.0], **override)
    assert (info.value.name, info.value.index) == (field, index)
    assert allowed in str(info.value)


# -------------------------------------------------------------------------------- sweeps


def test_friction_and_cg_height_are_sweepable_with_their_units():
    assert {"friction", "cg_height"} <= set(PARAM_FIELDS)
    assert {"friction", "friction_scale", "cg_height", "cg_height_scale"} <= set(SWEEPABLE)
    assert (UNITS["friction"], UNITS["cg_height"], UNITS["friction_scale"]) == ("-", "m", "-")


SWEEP = """
[loop]
plant = "dynamic"
actuator = "motor"
duration = 0.5
chunk_size = 4
kp = 0.3

[grid]
speed = [10.0, 20.0]
friction = [0.3, 0.6, 0.9]
"""


def test_a_sweep_over_friction_plans_and_runs(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    pl = plan(load_config(path))
    np.testing.assert_array_equal(pl.columns["friction"], [0.3, 0.6, 0.9] * 2)
    assert len(set(pl.ids)) == 6  # μ is part of each scenario's identity
    table = pq.read_table(run_sweep(load_config(path), tmp_path / "out.parquet")).to_pydict()
    assert table["friction"] == [0.3, 0.6, 0.9] * 2
    assert table["cg_height"] == [0.0] * 6
    assert all(math.isfinite(x) for x in table["iae"])
    # the linear dynamic plant has no grip limit: its runs do not depend on μ
    for k in ("iae", "peak_lateral_acceleration", "peak_steering_angle"):
        col = np.asarray(table[k]).reshape(2, 3)
        assert (col == col[:, :1]).all(), k


def test_a_sweep_refuses_a_friction_out_of_range_naming_the_key(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP.replace("friction = [0.3, 0.6, 0.9]", "friction = [0.3, 2.5]"))
    with pytest.raises(
        ParameterFileError,
        match=r"\[grid\] friction.*value 2\.5: friction must "
        r"be a finite number in \[0\.05, 2\]",
    ):
        load_config(path)


# ------------------------------------------------------------------------------ template


def test_the_template_documents_each_new_key_with_its_unit_and_range():
    for line in (
        "# cg_height = 0.55        # [0.01, 5] m, optional;",
        "# width = 1.3             # [0.05, 5] m, optional;",
        'model = "fiala"           # ' + " | ".join(f'"{m}"' for m in TIRE_MODELS),
        "friction = 0.9            # [0.05, 2]; peak friction coefficient mu",
        "# shape = 1.3             # (1, 2); C, default 1.3",
        "# curvature = 0.0         # (-inf, 1); E, default 0",
    ):
        assert line in TEMPLATE, line
    for figure in (
        "a CG height over wheelbase cg_height / (lf + lr)     [0, 1]",
        "a static stability factor width / (2 cg_height)      [0.15, inf)",
    ):
        assert figure in TEMPLATE


def test_the_template_tabulates_friction_per_road_surface_with_its_source():
    for s in ROAD_SURFACES.values():
        row = next(
            (x for x in TEMPLATE.splitlines() if x.startswith(f"#   {s.description} ")), None
        )
        assert row is not None, s.description
        cells = re.split(r"\s{2,}", row.removeprefix("#   "))
        low, _, high = cells[1].partition("-")
        assert (float(low), float(high or low), float(cells[2])) == (s.low, s.high, s.nominal)
        assert s.source.startswith(cells[3]), (cells[3], s.source)


def test_the_template_with_every_optional_grip_key_loads():
    text = TEMPLATE.replace('model = "fiala"', 'model = "magic-formula"')
    for key in ("cg_height", "width", r"\[tires.magic_formula\]", "shape", "curvature"):
        text, n = re.subn(rf"^# ({key})(?=[ =\]])", r"\1", text, flags=re.MULTILINE)
        assert n == 1, key
    s = parse_setup(tomllib.loads(text))
    assert (s.vehicle.cg_height, s.vehicle.width) == (0.55, 1.3)
    assert s.tires.model == MagicFormula(shape=1.3, curvature=0.0)
    # as written, the template is the paper's vehicle (the grip keys at their defaults)
    assert dataclasses.replace(parse_setup(tomllib.loads(TEMPLATE)), source=PAPER.source) == PAPER
