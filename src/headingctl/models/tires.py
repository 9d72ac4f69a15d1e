"""Lateral tire force models: linear, Fiala (brush) and Pacejka's Magic Formula.

Sign convention (the paper's, eqs. (8)-(11)): the lateral force of an axle
is F_y = C_α α for small slip, with α_f = δ − β_f and α_r = −β_r; a positive
slip angle gives a positive (leftward) force. ``c_alpha`` is the cornering
stiffness of whatever the force is computed for — the single-track plant
passes the stiffness of a whole *axle* (all its tires) with the normal load
of that axle, which is the same curve as one tire with per-tire stiffness
and load scaled by the number of tires (every model here is homogeneous of
degree one in (C_α, F_z, F)).

Every model is a pure function ``force(alpha, c_alpha, mu, fz, *shape)`` of
floats or numpy arrays (broadcasting), written with numpy ufuncs only and no
branches on values, so that the same function runs on arrays under numpy and
on floats under ``numba.njit``. A model is a small frozen record (its name,
its shape parameters with their ranges, :meth:`TireModel.force`,
:meth:`TireModel.peak_force`, :meth:`TireModel.peak_slip_angle`) and is
found through :data:`TIRE_MODELS`: adding a model is one class and one line
of that registry.

Units: α [rad], C_α [N/rad], μ [-], F_z [N], F_y [N].

References
----------
.. [Fiala] E. Fiala, "Seitenkräfte am rollenden Luftreifen", VDI-Zeitschrift
   96, 1954 (the brush model with a parabolic pressure distribution).
.. [Pac] H. B. Pacejka, *Tire and Vehicle Dynamics*, 3rd ed.,
   Butterworth-Heinemann, 2012: the brush model (ch. 3) and the Magic
   Formula (ch. 4).
.. [HG] R. Y. Hindiyeh and J. C. Gerdes, "A controller framework for
   autonomous drifting: design, stability, and experimental validation",
   J. Dyn. Syst. Meas. Control 136(5), 051015, 2014 (the Fiala form used at
   the handling limit, with peak and sliding friction μ_p, μ_s).
.. [PB] H. B. Pacejka and E. Bakker, "The Magic Formula tyre model",
   Vehicle System Dynamics 21(sup1), 1-18, 1992.
.. [Wong] J. Y. Wong, *Theory of Ground Vehicles*, 4th ed., Wiley, 2008,
   Table 1.3 (average coefficients of road adhesion, peak and sliding).
.. [Noon] R. K. Noon, *Engineering Analysis of Vehicular Accidents*, CRC
   Press, 1994 (coefficients of friction by surface).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from ..errors import ParameterError
from ..params import _validate, spec
from ..ranges import Range

__all__ = [
    "ROAD_SURFACES",
    "TIRE_MODELS",
    "Fiala",
    "Linear",
    "MagicFormula",
    "RoadSurface",
    "TireModel",
    "fiala_force",
    "linear_force",
    "magic_formula_force",
    "tire_model",
]

#: Smallest positive normal double: floors a denominator that is zero only with a zero load
#: (then the numerator is zero too and the force is 0, not 0/0).
_TINY = 2.2250738585072014e-308


def linear_force(alpha, c_alpha, mu, fz):  # type: ignore[no-untyped-def]
    """Linear tire: F_y = C_α α, unbounded (the paper's eqs. (10)-(11)).

    ``mu`` and ``fz`` do not enter; they are taken so that every model has one
    signature, and broadcast into the result's shape.
    """
    return c_alpha * alpha + 0.0 * (mu * fz)  # ref eq. (10)-(11) of the paper: F = C α


def fiala_force(alpha, c_alpha, mu, fz):  # type: ignore[no-untyped-def]
    """Fiala brush model with one friction coefficient, N.

    For |α| < α_sl = atan(3 μ F_z / C_α),

        F_y = C_α tan α − C_α² / (3 μ F_z) |tan α| tan α + C_α³ / (27 μ² F_z²) tan³ α,

    and F_y = μ F_z sgn α beyond: the form of Hindiyeh & Gerdes [HG]_ with
    μ_p = μ_s = μ (their sign is F = −C α; the paper's is F = +C α), from
    Fiala's brush model with a parabolic pressure distribution [Fiala]_,
    [Pac]_ ch. 3. With s = C_α tan α / (3 μ F_z) it is
    F_y = μ F_z sgn(s) (1 − (1 − |s|)³) for |s| ≤ 1, which is how it is
    computed: α is clipped to ±α_sl before the tangent, so that |s| ≤ 1, no
    branch is taken and α beyond ±π/2 cannot wrap the tangent. The curve is
    C² at the slide angle (its first and second derivatives vanish there).
    """
    fz3 = 3.0 * mu * fz
    slide = np.arctan(fz3 / c_alpha)  # ref: α_sl = atan(3 μ F_z / C_α) [HG]
    t = np.tan(np.minimum(np.maximum(alpha, -slide), slide))
    s = c_alpha * t / np.maximum(fz3, _TINY)
    # ref [HG] Fiala: C t − C² |t| t / (3 μ F_z) + C³ t³ / (27 μ² F_z²) = μ F_z (3 s − 3 s|s| + s³)
    return mu * fz * s * (3.0 - 3.0 * np.abs(s) + s * s)


def magic_formula_force(alpha, c_alpha, mu, fz, shape, curvature):  # type: ignore[no-untyped-def]
    """Pacejka's Magic Formula for the side force, N ([PB]_; [Pac]_ ch. 4).

    F_y = D sin(C atan(B α − E (B α − atan(B α)))) with D = μ F_z (the peak),
    C the shape factor, E the curvature factor and B = C_α / (C D), so that
    the slope at zero slip, B C D, is the cornering stiffness C_α. No
    horizontal or vertical shifts (a symmetric tire: F(−α) = −F(α)). ``shape``
    is C and ``curvature`` E; :class:`MagicFormula` holds their defaults and ranges.
    """
    d = mu * fz
    b = c_alpha / (shape * np.maximum(d, 1e-12 * c_alpha))  # B = C_α / (C D); D floored: 0·finite
    x = b * alpha
    # ref [PB] (the Magic Formula): y = D sin[C arctan{B x − E (B x − arctan B x)}]
    return d * np.sin(shape * np.arctan(x - curvature * (x - np.arctan(x))))


def _param(default: float, unit: str, **bounds: float) -> Any:
    """A :func:`~headingctl.params.spec` field with a default value."""
    return spec(Range(unit, **bounds), default=default)


@dataclass(frozen=True, slots=True, kw_only=True)
class TireModel:
    """Base of the tire-model records (see :data:`TIRE_MODELS`).

    A subclass sets ``name`` (its registry key) and ``kernel`` (a pure force
    function ``kernel(alpha, c_alpha, mu, fz, *shape)``), declares its shape
    parameters as :func:`~headingctl.params.spec` fields and returns them in
    :meth:`kernel_arguments`, and gives its peak force and peak (or slide) slip angle.
    """

    name: ClassVar[str]
    kernel: ClassVar[Any]

    def __post_init__(self) -> None:
        _validate(self)

    def kernel_arguments(self) -> tuple[float, ...]:
        """The kernel's arguments after (alpha, c_alpha, mu, fz), in order."""
        return tuple(float(getattr(self, f.name)) for f in fields(self))

    @classmethod
    def parameters(cls) -> dict[str, str]:
        """Shape parameters and their valid ranges (text), by field name."""
        return {f.name: f.metadata["range"].describe() for f in fields(cls)}

    def force(self, alpha, c_alpha, mu, fz):  # type: ignore[no-untyped-def]
        """Lateral force F_y [N] at slip angle ``alpha`` [rad], arguments broadcast.

        Parameters
        ----------
        alpha : float or array [rad]
        c_alpha : float or array [N/rad], > 0
            Cornering stiffness (slope at zero slip) of the tire or axle.
        mu : float or array [-], > 0
            Friction coefficient (peak force over normal load).
        fz : float or array [N], >= 0
            Normal load of the tire or axle.
        """
        a, c, m, z = _checked(self.name, alpha=alpha, c_alpha=c_alpha, mu=mu, fz=fz)
        return type(self).kernel(a, c, m, z, *self.kernel_arguments())

    def peak_force(self, mu, fz):  # type: ignore[no-untyped-def]
        """Largest |F_y| the model gives, N (μ F_z; ``inf`` for the linear tire)."""
        _, _, m, z = _checked(self.name, mu=mu, fz=fz)
        return m * z

    def peak_slip_angle(self, c_alpha, mu, fz):  # type: ignore[no-untyped-def]
        """Slip angle at which |F_y| first reaches :meth:`peak_force`, rad."""
        raise NotImplementedError


@dataclass(frozen=True, slots=True, kw_only=True)
class Linear(TireModel):
    """F_y = C_α α: today's model (paper eqs. (10)-(11)), with no friction limit."""

    name: ClassVar[str] = "linear"
    kernel: ClassVar[Any] = staticmethod(linear_force)

    def peak_force(self, mu, fz):  # type: ignore[no-untyped-def]
        """``inf``: the linear tire has no peak."""
        _, _, m, z = _checked(self.name, mu=mu, fz=fz)
        return np.full(np.broadcast(m, z).shape, np.inf)[()]

    def peak_slip_angle(self, c_alpha, mu, fz):  # type: ignore[no-untyped-def]
        """``inf``: the linear tire has no peak."""
        _, c, m, z = _checked(self.name, c_alpha=c_alpha, mu=mu, fz=fz)
        return np.full(np.broadcast(c, m, z).shape, np.inf)[()]


@dataclass(frozen=True, slots=True, kw_only=True)
class Fiala(TireModel):
    """Fiala brush tire, saturating at μ F_z from the slide angle on (see :func:`fiala_force`)."""

    name: ClassVar[str] = "fiala"
    kernel: ClassVar[Any] = staticmethod(fiala_force)

    def peak_slip_angle(self, c_alpha, mu, fz):  # type: ignore[no-untyped-def]
        """Slide angle α_sl = atan(3 μ F_z / C_α), rad: full sliding from there on [HG]_."""
        _, c, m, z = _checked(self.name, c_alpha=c_alpha, mu=mu, fz=fz)
        return np.arctan(3.0 * m * z / c)  # ref [HG]: α_sl


@dataclass(frozen=True, slots=True, kw_only=True)
class MagicFormula(TireModel):
    """Pacejka's Magic Formula with D = μ F_z and B C D = C_α (see :func:`magic_formula_force`).

    Attributes
    ----------
    shape : float [-], in (1, 2)
        C. Default 1.3, Pacejka & Bakker's typical value for the side force
        [PB]_ (CommonRoad's MF 5.2 passenger-car set has p_Cy1 = 1.35). Above
        1 the curve has a peak (at 1 it only tends to D); below 2 the force
        keeps its sign at large slip (it tends to D sin(C π/2) > 0).
    curvature : float [-], < 1
        E. Default 0 (the same MF 5.2 set has p_Ey1 = −0.0075). E < 1 keeps
        B α − E (B α − atan B α) increasing without bound, so that the peak
        exists and the force rises monotonically up to it; E < 0 sharpens
        the peak, E → 1 flattens it.
    """

    name: ClassVar[str] = "magic-formula"
    kernel: ClassVar[Any] = staticmethod(magic_formula_force)

    shape: float = _param(1.3, "-", gt=1.0, lt=2.0)
    curvature: float = _param(0.0, "-", lt=1.0)

    @property
    def peak_argument(self) -> float:
        """x_m = B α_m: the root of x − E (x − atan x) = tan(π / (2 C)), [-].

        The left side is increasing for E < 1 (its slope is 1 − E x²/(1 + x²)
        > 0), so the root is unique and bracketed by [0, tan(π/(2C)) / min(1, 1 − E)].
        """
        from scipy.optimize import brentq  # here: a set-up builds a tire model, scipy is slow

        target = math.tan(math.pi / (2.0 * self.shape))
        e = self.curvature
        return float(
            brentq(
                lambda x: x - e * (x - math.atan(x)) - target,
                0.0,
                target / min(1.0, 1.0 - e),
                xtol=1e-15,
                rtol=1e-15,
            )
        )

    def peak_slip_angle(self, c_alpha, mu, fz):  # type: ignore[no-untyped-def]
        """α_m = x_m / B = x_m C μ F_z / C_α, rad, where F_y = D (sin = 1)."""
        _, c, m, z = _checked(self.name, c_alpha=c_alpha, mu=mu, fz=fz)
        return self.peak_argument * self.shape * m * z / c


#: The tire models by name. A new model is one :class:`TireModel` subclass and one line here.
TIRE_MODELS: Mapping[str, type[TireModel]] = MappingProxyType(
    {
        Linear.name: Linear,
        Fiala.name: Fiala,
        MagicFormula.name: MagicFormula,
    }
)


def tire_model(name: str, *, field: str = "tires.model", **parameters: Any) -> TireModel:
    """Build the registered model ``name`` with its shape ``parameters``.

    ``field`` names the setting in errors (e.g. a parameter file's key).
    Unknown names and unknown parameters raise :class:`ParameterError`.
    """
    cls = TIRE_MODELS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ParameterError(field, name, f"one of {tuple(TIRE_MODELS)}")
    known = cls.parameters()
    for key in parameters:
        if key not in known:
            allowed = f"one of {tuple(known)}" if known else "none (the model has no parameters)"
            raise ParameterError(f"{field} {name!r} parameter {key!r}", parameters[key], allowed)
    return cls(**parameters)


# Ranges of the force functions' arguments (the records validate their own fields).
_ARG_RANGES: dict[str, Range] = {
    "alpha": Range("rad"),
    "c_alpha": Range("N/rad", gt=0.0),
    "mu": Range("-", gt=0.0),
    "fz": Range("N", ge=0.0),
}


def _checked(model: str, **args: Any) -> tuple[Any, ...]:
    """Arrays of the arguments (all finite, in range), or a range error naming the first bad
    element as ``<model>.<argument>[index]`` (flat index). Unused arguments come back as
    ``None``."""
    out = []
    for key in ("alpha", "c_alpha", "mu", "fz"):
        if key not in args:
            out.append(None)
            continue
        out.append(_ARG_RANGES[key].check_array(f"{model}.{key}", args[key]))
    return tuple(out)


@dataclass(frozen=True, slots=True, kw_only=True)
class RoadSurface:
    """Documented peak friction coefficient of a road surface.

    Attributes
    ----------
    description : str
    low, high : float [-]
        Range of the values cited: low is the sliding value (what a tire keeps past its
        peak) or the lowest cited, high the highest peak cited.
    nominal : float [-]
        A peak value, the one a default uses.
    source : str
    """

    description: str
    low: float
    high: float
    nominal: float
    source: str


#: Friction coefficients μ by road surface: the peak bounds the lateral force (the tire models'
#: μ F_z); the sliding value, 5-30 % lower, is the floor of the range. Tires, tread depth,
#: temperature and speed move these; Noon's values (accident reconstruction) are not split
#: into peak and sliding.
ROAD_SURFACES: Mapping[str, RoadSurface] = MappingProxyType(
    {
        "dry-asphalt": RoadSurface(
            description="asphalt or concrete, dry",
            low=0.8,
            high=1.0,
            nominal=0.9,
            source="Wong 2008 Table 1.3: peak 0.8-0.9 (sliding 0.75); modern passenger tires reach "
            "about 1.0 (CommonRoad's MF 5.2 passenger set: p_Dy1 = 1.05)",
        ),
        "wet-asphalt": RoadSurface(
            description="asphalt, wet",
            low=0.5,
            high=0.7,
            nominal=0.6,
            source="Wong 2008 Table 1.3: peak 0.5-0.7 (sliding 0.45-0.6)",
        ),
        "wet-concrete": RoadSurface(
            description="concrete, wet",
            low=0.7,
            high=0.8,
            nominal=0.8,
            source="Wong 2008 Table 1.3: peak 0.8 (sliding 0.7)",
        ),
        "gravel": RoadSurface(
            description="gravel",
            low=0.55,
            high=0.6,
            nominal=0.6,
            source="Wong 2008 Table 1.3: peak 0.6 (sliding 0.55)",
        ),
        "dry-earth": RoadSurface(
            description="earth road, dry",
            low=0.65,
            high=0.68,
            nominal=0.68,
            source="Wong 2008 Table 1.3: peak 0.68 (sliding 0.65)",
        ),
        "wet-earth": RoadSurface(
            description="earth road, wet",
            low=0.4,
            high=0.55,
            nominal=0.55,
            source="Wong 2008 Table 1.3: peak 0.55 (sliding 0.4-0.5)",
        ),
        "wet-grass": RoadSurface(
            description="grassy field, wet",
            low=0.2,
            high=0.2,
            nominal=0.2,
            source="Noon 1994: wet grassy field 0.20",
        ),
        "snow": RoadSurface(
            description="snow, hard-packed",
            low=0.15,
            high=0.25,
            nominal=0.2,
            source="Wong 2008 Table 1.3: peak 0.2 (sliding 0.15); Noon 1994: snow 0.20-0.25",
        ),
        "ice": RoadSurface(
            description="ice",
            low=0.07,
            high=0.15,
            nominal=0.1,
            source="Wong 2008 Table 1.3: peak 0.1 (sliding 0.07); Noon 1994: ice 0.10-0.15",
        ),
    }
)
