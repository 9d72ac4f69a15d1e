"""What every number may be: one range record, one table of physical ranges, one check.

A :class:`Range` states a quantity's unit and bounds. :meth:`Range.check` refuses a
scalar outside it, :meth:`Range.check_array` an array (naming the index of the first
bad entry), both with a :class:`RangeError` that names the quantity, its value and
the range. A :class:`Derived` figure is computed from inputs (the total gear ratio, a
tire's cornering stiffness, a time constant …) and has a range of its own; when it
falls outside, the error names the *input* to blame — the one whose reference value
would bring the figure nearest its range (:func:`blame`) — and the figure that went
wrong. The parameter records (:mod:`headingctl.params`), the array record
:class:`~headingctl.params.LoopParams`, the simulation scenario, the design
spec, the time-optimal bound and the functions that take numbers all check through
this module; the parameter-file reader turns a :class:`RangeError` into one line that
names the file and the key the user wrote.

The physical ranges
-------------------
Each range covers a real ground vehicle, tire and DC steering motor, from a
wheelchair-sized robot (about 10 kg, 0.4 m wheelbase, 12–24 V) to a heavy truck
(40–44 t on EU roads, more as a road train; 6–8 m wheelbase; 24 V), with a margin of
about a factor of two to ten beyond what the sources below print, so that no real
vehicle is refused, while a value off by a unit prefix (g for kg, mH for H, rpm for
rad/s) or by many orders of magnitude is. The paper's vehicle (Behera et al. 2019,
Tables 1–3) lies well inside every range. Sources and reasoning, per group:

* Body: masses and wheelbases of wheelchairs (ISO 7176: 15–150 kg, 0.4–0.6 m), cars,
  buses and trucks (Wong, *Theory of Ground Vehicles*, 4th ed., ch. 5; EU directive
  96/53/EC: 40–44 t, 12 m rigid length). Yaw inertia I_z = m k² with the radius of
  gyration k from 0.07 m (a 10 kg robot) to 4.5 m (a long truck). The *dynamic
  index* I_z / (m l_f l_r) is 0.8–1.2 for cars (Milliken & Milliken, *Race Car
  Vehicle Dynamics*, ch. 5) and 1 for two point masses at the axles (paper eq. 24).
* Tires: Hewson (2005)'s inputs for passenger, truck and small pneumatic tires
  (aspect ratio 0.25–1.0, belt 2–30 mm, rim radius 3–63 in, tread 2–45 cm, sidewall
  deflection about 10–20 % of the section height); the belt's compression modulus
  from soft rubber (0.1 MPa) to steel (200 GPa). Cornering stiffness per unit load
  C_α/F_z is 0.08–0.3 per degree for car and truck tires (Pacejka, *Tire and Vehicle
  Dynamics*, ch. 1; Wong ch. 1), higher on lightly loaded tires (the paper's front
  axle: 0.8 per degree). Understeer gradients of real vehicles lie within a few
  degrees per g (Wong ch. 5).
* Grip: the peak friction coefficient μ of tire and road, from ice (Wong Table 1.3:
  peak 0.1, sliding 0.07; wet ice at 0 °C about 0.05) to racing slicks on dry asphalt
  (peak 1.5–1.7, Milliken & Milliken ch. 2): [0.05, 2]. The margin is narrower than
  elsewhere because μ is: no rubber on a road reaches 2 (a lateral acceleration above
  about 1.7 g without downforce), and aerodynamic downforce, which is how race cars
  corner harder, is no friction and is not modelled. The road surfaces are tabulated
  in :data:`headingctl.models.tires.ROAD_SURFACES`.
* CG height and vehicle width: from a low robot (a 1:10 model car: CG about 3 cm above
  the ground, wheels 15 cm apart) to a loaded heavy truck (CG 1.5–2.2 m, track about
  1.8 m: Gillespie, *Fundamentals of Vehicle Dynamics*, Table 9.1; within the 2.55 m
  width limit of EU directive 96/53/EC). Two checks of the body as a whole: a CG
  higher than the wheelbase is no vehicle (cars have h / l ≈ 0.2, trucks and buses
  up to 0.5, a loaded forklift about 0.6; at h = l a vehicle with its CG at
  mid-wheelbase lifts an axle braking at 0.5 g), and the static stability factor
  t / (2 h) is 1.1–1.7 for cars and 0.4–0.6 for heavy trucks (Gillespie Table 9.1):
  below 0.15 a rigid vehicle tips over on a side slope of 8.5°.
* Motor: data sheets of small and medium brushed DC motors (Maxon, Faulhaber,
  Portescap; 1 W to 5 kW): terminal resistance 0.01–100 Ω, inductance 10 µH–100 mH,
  K_t = K_b 1–1000 mN m/A, rotor inertia 0.1 g cm² – 100 kg cm² (with the load
  reflected), electrical time constants 0.01–10 ms and mechanical ones 1–500 ms,
  no-load speeds 100–30 000 rpm. In SI units K_t and K_b are the same constant
  (their ratio 1, to the data sheet's rounding and losses). Supplies from 3 V to an
  800 V drive. Steering gear trains from direct drive (N = 1) to the paper's
  3554:1; front-wheel angle limits from a few degrees to 85° (forklifts, robots).
* Simulation: speeds from a creeping robot (0.1 m/s) to 100 m/s; steps from 1 µs
  (a fifth of the shortest electrical time constant's resolution needs) to 1 s;
  controller rates from 1 Hz to the step's own rate (the output grid resolves no
  faster sampling); heading steps up to half a turn.

Every derived figure's range is checked wherever the figure is formed, so that
nothing downstream can overflow, divide by zero or print ``null`` where a number is
expected.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ParameterError
from .units import DEG, GRAVITY

__all__ = [
    "Derived",
    "Range",
    "RangeError",
    "blame",
    "departure",
    "show",
]


def show(value: Any) -> str:
    """A value as it would be written: compact for huge integers, 12 digits for floats."""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        text = str(int(value))
        digits = len(text.lstrip("-"))
        if digits > 15:
            sign = "-" if text.startswith("-") else ""
            body = text.lstrip("-")
            return f"{sign}{body[0]}.{body[1:4]}e+{digits - 1} (an integer of {digits} digits)"
        return text
    if isinstance(value, numbers.Real):
        x = float(value)
        if math.isfinite(x) and x != 0 and not 1e-4 <= abs(x) < 1e6:
            mantissa, exponent = f"{x:.11e}".split("e")
            return f"{mantissa.rstrip('0').rstrip('.')}e{exponent}"
        return repr(float(f"{x:.12g}")) if math.isfinite(x) else repr(x)
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        items = [show(v) for v in value[:6]]
        more = f", ... ({len(value)} entries)" if len(value) > 6 else ""
        return "[" + ", ".join(items) + more + "]"
    if isinstance(value, dict):
        return "{...}"
    return repr(value)


def _fmt(x: float) -> str:
    return f"{x:g}"


class RangeError(ParameterError):
    """A number outside its range, or an input that makes a derived figure leave its range.

    Attributes
    ----------
    field : str
        The quantity as named by the caller, with ``[index]`` for an array entry.
    name : str
        The same without the index.
    index : int or None
        Index of the first bad entry of an array (``None`` for a scalar).
    value : object
        The value given (in the range's unit, or as written).
    allowed : str
        What is allowed.
    range : Range
        The range that was left: the input's own, or the derived figure's.
    number : float
        The quantity that left ``range``, SI (``nan`` for a value that is no number).
    quantity : str
        What left its range: ``name`` for an input, the figure's name for a derived one.
    derived : Derived or None
        The derived figure that left its range, if it was one.
    """

    def __init__(
        self,
        name: str,
        value: Any,
        allowed: str,
        *,
        range: Range,
        number: float = math.nan,
        index: int | None = None,
        derived: Derived | None = None,
    ) -> None:
        field = name if index is None else f"{name}[{index}]"
        super().__init__(field, value, allowed)
        self.name = name
        self.index = index
        self.range = range
        self.number = number
        self.derived = derived
        self.quantity = derived.name if derived is not None else name
        # the value as it would be written (a 400-digit integer in a few characters)
        self.args = (
            f"{field} = {show(value)}: {self.consequence}"
            if derived is not None
            else f"{field} = {show(value)}: must be {allowed}",
        )

    @property
    def consequence(self) -> str:
        """``gives <figure> of <value> <unit>, outside <interval>`` (derived figures)."""
        r = self.range
        if self.derived is not None:
            label = self.derived.label
        else:  # an input computed from others (lf from the corner masses)
            label = f"{r.label} ({self.name})" if r.label else self.name
        return f"gives {label} of {r.shown(self.number)}, outside {r.interval()}"


@dataclass(frozen=True, slots=True)
class Range:
    """The valid values of one quantity.

    Parameters
    ----------
    unit : str
        Unit in which the bounds are stated and values are shown (``"-"``: none).
    gt, ge, lt, le : float, optional
        Open / closed lower and upper bounds, in ``unit``.
    scale : float
        SI value of one ``unit`` (e.g. :data:`~headingctl.units.DEG` for an angle held
        in radians and bounded in degrees).
    integer : bool
        Only whole numbers (Python or numpy integers, not floats or booleans).
    magnitude : bool
        The bounds apply to ``|x|`` (a heading step of either sign).
    label : str
        What the quantity is, for messages about a figure computed from others
        ("a vehicle mass").

    Examples
    --------
    >>> r = Range("kg", ge=10, le=1e5, label="a vehicle mass")
    >>> r.check("mass", 924)
    924.0
    >>> r.describe()
    'a finite number in [10, 100000] kg'
    """

    unit: str = "-"
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    scale: float = 1.0
    integer: bool = False
    magnitude: bool = False
    label: str = ""

    # -- bounds ---------------------------------------------------------------------

    @property
    def low(self) -> float | None:
        """The lower bound, SI (``None``: unbounded)."""
        b = self.gt if self.gt is not None else self.ge
        return None if b is None else b * self.scale

    @property
    def high(self) -> float | None:
        """The upper bound, SI (``None``: unbounded)."""
        b = self.lt if self.lt is not None else self.le
        return None if b is None else b * self.scale

    def _u(self) -> str:
        return f" {self.unit}" if self.unit and self.unit != "-" else ""

    def interval(self) -> str:
        """The bounds as an interval with the unit, e.g. ``"[10, 100000] kg"``."""
        lo = self.gt if self.gt is not None else self.ge
        hi = self.lt if self.lt is not None else self.le
        if self.magnitude and lo is None and hi is not None:
            return f"|x| {'<' if self.lt is not None else '<='} {_fmt(hi)}{self._u()}"
        left = "(" if self.gt is not None or lo is None else "["
        right = ")" if self.lt is not None or hi is None else "]"
        a = "-inf" if lo is None else _fmt(lo)
        b = "inf" if hi is None else _fmt(hi)
        mag = "|x| in " if self.magnitude else ""
        return f"{mag}{left}{a}, {b}{right}{self._u()}"

    def describe(self) -> str:
        """What is allowed, e.g. ``"a finite number in (0, 0.1) m"`` or ``"> 0 kg"``."""
        kind = "a whole number" if self.integer else "a finite number"
        lo = (">", self.gt) if self.gt is not None else (">=", self.ge)
        hi = ("<", self.lt) if self.lt is not None else ("<=", self.le)
        if self.magnitude:
            return f"{kind} with {self.interval()}"
        if lo[1] is not None and hi[1] is not None:
            return f"{kind} in {self.interval()}"
        if lo[1] is not None:
            return f"{kind} {lo[0]} {_fmt(lo[1])}{self._u()}"
        if hi[1] is not None:
            return f"{kind} {hi[0]} {_fmt(hi[1])}{self._u()}"
        return f"{kind}{self._u()}"

    def shown(self, x: float) -> str:
        """An SI value in the range's unit, to 3 digits, e.g. ``"6.63e+305 N/rad"``."""
        return f"{x / self.scale:.3g}{self._u()}"

    def with_bounds(self, **bounds: float | None) -> Range:
        """The same quantity with other bounds (a range that depends on other inputs)."""
        fields = {
            k: getattr(self, k)
            for k in ("unit", "gt", "ge", "lt", "le", "scale", "integer", "magnitude", "label")
        }
        if any(k in bounds for k in ("gt", "ge")):
            fields.update(gt=None, ge=None)
        if any(k in bounds for k in ("lt", "le")):
            fields.update(lt=None, le=None)
        fields.update(bounds)
        return Range(**fields)

    # -- membership -----------------------------------------------------------------

    def contains(self, x: float) -> bool:
        """Whether the SI value ``x`` (a float) lies in the range."""
        if not math.isfinite(x):
            return False
        v = abs(x) / self.scale if self.magnitude else x / self.scale
        if self.gt is not None and not v > self.gt:
            return False
        if self.ge is not None and not v >= self.ge:
            return False
        if self.lt is not None and not v < self.lt:
            return False
        return not (self.le is not None and not v <= self.le)

    def mask(self, a: np.ndarray) -> np.ndarray:
        """Elementwise :meth:`contains` of a float array (SI)."""
        # (comparisons with NaN are False, without a warning; LoopParams checks a dozen
        # figures of every scenario, so this stays lean)
        v = np.abs(a) if self.magnitude else a
        if self.scale != 1.0:
            v = v / self.scale
        ok = np.isfinite(v)
        if self.gt is not None:
            ok &= v > self.gt
        if self.ge is not None:
            ok &= v >= self.ge
        if self.lt is not None:
            ok &= v < self.lt
        if self.le is not None:
            ok &= v <= self.le
        return ok

    def distance(self, x: float) -> float:
        """How far the SI value ``x`` lies outside the range (0 inside, ``inf`` for NaN).

        A ratio (its logarithm) where the value and the bound it crosses have one sign,
        and more than any ratio of floats where they do not; used to rank the inputs
        that :func:`blame` considers.
        """
        if math.isnan(x):
            return math.inf
        if self.contains(x):
            return 0.0
        v = abs(x) if self.magnitude else x
        lo, hi = self.low, self.high
        if lo is not None and v <= lo:
            return _gap(lo, v)
        if hi is not None and v >= hi:
            return _gap(v, hi)
        return math.inf  # ±inf beyond an open side

    # -- checks ---------------------------------------------------------------------

    def _number(self, name: str, value: Any, shown: Any) -> float:
        """``value`` as a float (±inf for a huge integer), or RangeError for no number."""
        ok = isinstance(
            value, numbers.Integral if self.integer else numbers.Real
        ) and not isinstance(value, bool | np.bool_)
        if not ok:
            raise RangeError(name, shown, self.describe(), range=self)
        try:
            return float(value)
        except OverflowError:  # an integer beyond the float range
            return math.inf if value > 0 else -math.inf

    def _allowed(self, note: str) -> str:
        return f"{self.describe()} ({note})" if note else self.describe()

    def check(self, name: str, value: Any, *, note: str = "") -> float:
        """``value`` (SI) as a float, or :class:`RangeError` unless it lies in the range.

        The value is shown in the range's unit in the error; ``note`` says why the
        bounds are what they are, where they depend on other inputs.
        """
        x = self._number(name, value, value)
        if not self.contains(x):
            # in the range's unit (to 12 digits, hiding the rounding of the conversion)
            shown = (
                float(f"{x / self.scale:.12g}") if self.scale != 1.0 and math.isfinite(x) else value
            )
            raise RangeError(name, shown, self._allowed(note), range=self, number=x)
        return int(value) if self.integer else x

    def check_given(self, name: str, raw: Any, *, note: str = "") -> float:
        """A value given in the range's unit (a file or a command line), as SI.

        The error shows ``raw`` as written.
        """
        x = self._number(name, raw, raw)
        if self.integer:
            si = x
        elif math.isfinite(x):
            si = x * self.scale
        else:
            si = x
        if not self.contains(si):
            raise RangeError(name, raw, self._allowed(note), range=self, number=si)
        return int(raw) if self.integer else si

    def check_array(self, name: str, values: Any) -> np.ndarray:
        """``values`` (SI) as a float array, or :class:`RangeError` naming the first bad entry.

        The error's ``name`` is ``name`` and its ``index`` the entry's flat index (``None``
        for a 0-d value), so that a caller can say which input and which scenario it was.
        """
        try:
            raw = np.asarray(values)
            if raw.dtype.kind not in "iuf":  # booleans, strings, objects: entry by entry
                raise TypeError
            a = np.asarray(raw, dtype=float)
        except (TypeError, ValueError, OverflowError):
            # entries that are no numbers (or integers beyond the float range): find the first
            flat = list(np.asarray(values, dtype=object).ravel()) if np.ndim(values) else [values]
            for k, v in enumerate(flat):
                try:
                    self.check(name, v)
                except RangeError as e:
                    raise RangeError(
                        name,
                        e.value,
                        e.allowed,
                        range=self,
                        number=e.number,
                        index=k if np.ndim(values) else None,
                    ) from None
            raise RangeError(name, values, f"numbers ({self.describe()})", range=self) from None
        ok = self.mask(a)
        if not ok.all():
            k = int(np.flatnonzero(~ok.ravel())[0])
            x = float(a.ravel()[k])
            shown = float(f"{x / self.scale:.12g}") if self.scale != 1.0 and math.isfinite(x) else x
            raise RangeError(
                name, shown, self.describe(), range=self, number=x, index=k if a.ndim else None
            )
        return a


def _gap(a: float, b: float) -> float:
    """How far b lies below a (a > b)."""
    if math.isinf(a) or math.isinf(b):
        return math.inf
    if a > 0 and b > 0:
        return math.log(a / b) if math.isfinite(a / b) else 1e4
    if a < 0 and b < 0:
        return math.log(b / a) if math.isfinite(b / a) else 1e4
    # across zero: farther than any ratio of two floats (|log| <= 1500)
    return 1e4 + math.log1p(min(abs(a - b), 1e300))


def departure(value: Any, reference: Any) -> float:
    """How far an input lies from its reference: |log(value / reference)| (0 if not comparable).

    A list (gear stages) counts by its product.
    """
    if isinstance(value, list | tuple) and isinstance(reference, list | tuple):
        try:
            value, reference = math.prod(value), math.prod(reference)
        except TypeError:
            return 0.0
    try:
        ratio = float(value) / float(reference)
    except (TypeError, ValueError, OverflowError, ZeroDivisionError):
        return 0.0
    return abs(math.log(ratio)) if ratio > 0 and math.isfinite(ratio) else 0.0


def blame(candidates: Iterable[Any], rank_with: Callable[[Any], tuple[float, ...] | None]) -> Any:
    """The candidate input whose reference value brings a derived figure nearest its range.

    Parameters
    ----------
    candidates : iterable of str
        Inputs of the figure, in the order to prefer among equals.
    rank_with : callable
        ``rank_with(c)`` → a tuple that sorts first for the best fix: the figure's
        :meth:`Range.distance` with input ``c`` set to its reference value, then (among
        equal distances) minus the :func:`departure` of ``c`` from its reference;
        ``None`` where that leaves the figure as it is (the reference equals the value
        given, or the input does not move the figure): no evidence.

    Returns
    -------
    str or None
        The candidate of the least rank — even where no single input set back puts the
        figure nearer (two inputs moved apart, say), it is the one that moves it least
        the wrong way; ``None`` when no candidate moves the figure.

    Notes
    -----
    A counterfactual: the input to change is the one that, alone set back to a known
    good vehicle's value, would most nearly put the figure right; among inputs that
    would each put it right, the one that departs most from the good vehicle. An input
    the user left at the reference is never blamed, so with one value changed from a
    good vehicle that value is named.
    """
    best, best_rank = None, None
    for c in candidates:
        rank = rank_with(c)
        if rank is not None and (best_rank is None or rank < best_rank):
            best, best_rank = c, rank
    return best


@dataclass(frozen=True, slots=True)
class Derived:
    """A figure computed from inputs, with its own range.

    Parameters
    ----------
    name : str
        e.g. ``"cornering_stiffness_per_tire"``.
    label : str
        e.g. ``"a cornering stiffness per tire (Hewson, eq. 28)"``.
    range : Range
    inputs : tuple of str
        Names of the inputs ``formula`` takes, in order.
    formula : callable
        ``formula(*inputs)`` on floats or on arrays of one shape.
    """

    name: str
    label: str
    range: Range
    inputs: tuple[str, ...]
    formula: Callable[..., Any]

    def of(self, values: Mapping[str, Any]) -> Any:
        """The figure for the inputs in ``values`` (each within its own range: finite)."""
        return self.formula(*(values[k] for k in self.inputs))

    def _distance(self, values: Mapping[str, Any]) -> float:
        try:
            x = float(self.of(values))
        except (ArithmeticError, ValueError, TypeError):
            return math.inf
        return self.range.distance(x)

    def culprit(
        self, values: Mapping[str, float], references: Iterable[Mapping[str, float]]
    ) -> str:
        """The input to blame (:func:`blame`), trying each set of reference values in turn."""
        x0 = float(self.of(values))
        d0 = (self.range.distance(x0), -math.inf)  # a fix must come nearer
        fallback = None
        for ref in references:

            def with_ref(k: str, ref: Mapping[str, float] = ref) -> tuple[float, float] | None:
                if k not in ref or ref[k] == values[k]:
                    return None
                trial = {**values, k: ref[k]}
                try:
                    if float(self.of(trial)) == x0:
                        return None  # the input does not move the figure
                except (ArithmeticError, ValueError, TypeError):
                    pass
                return (self._distance(trial), -departure(values[k], ref[k]))

            found = blame(self.inputs, with_ref)
            if found is not None and with_ref(found) < d0:  # type: ignore[operator]
                return found
            fallback = fallback or found
        return fallback or self.inputs[0]

    def check(
        self,
        values: Mapping[str, Any],
        *,
        references: Iterable[Mapping[str, float]],
        prefix: str = "",
        shown: Mapping[str, tuple[str, Any]] | None = None,
    ) -> None:
        """RangeError naming the input to blame unless the figure lies in its range.

        Parameters
        ----------
        values : mapping
            Every input, SI floats.
        references : iterable of mapping
            Reference values of the inputs (a known good vehicle), tried in turn.
        prefix : str
            Prepended to the input's name (``"Actuator."``).
        shown : mapping, optional
            input → (name, value) to show instead (``gear_ratio`` → the stages).
        """
        x = float(self.of(values))
        if self.range.contains(x):
            return
        k = self.culprit(values, references)
        name, value = (shown or {}).get(k, (k, values[k]))
        r = self.range
        raise RangeError(
            f"{prefix}{name}",
            value,
            f"a value giving {self.label} in {r.interval()} (it gives {r.shown(x)})",
            range=r,
            number=x,
            derived=self,
        )

    def check_array(
        self, values: Mapping[str, np.ndarray], references: Iterable[Mapping[str, float]] = ()
    ) -> None:
        """:meth:`check` for arrays of S scenarios: the first bad scenario, and its culprit.

        Each input's median over the scenarios is tried as a reference first (in a
        sweep, the input that varies is the likely cause), then ``references``.
        """
        x = np.asarray(self.of(values), dtype=float)
        ok = self.range.mask(x)
        if ok.all():
            return
        k = int(np.flatnonzero(~ok.ravel())[0])
        one = {
            n: float(np.ravel(values[n])[k] if np.ndim(values[n]) else values[n])
            for n in self.inputs
        }
        medians = {n: float(np.median(values[n])) for n in self.inputs}
        name = self.culprit(one, [medians, *references])
        r = self.range
        raise RangeError(
            name,
            float(f"{one[name]:.12g}"),
            f"a value giving {self.label} in {r.interval()} "
            f"(it gives {r.shown(float(x.ravel()[k]))})",
            range=r,
            number=float(x.ravel()[k]),
            index=k if x.ndim else None,
            derived=self,
        )


# =====================================================================================
# The physical ranges (see the module docstring for the sources and the reasoning).

# -- body ---------------------------------------------------------------------------
MASS = Range("kg", ge=10.0, le=1e5, label="a vehicle mass")
YAW_INERTIA = Range("kg m^2", ge=0.05, le=2e6, label="a yaw inertia")
CG_TO_AXLE = Range("m", ge=0.01, le=10.0, label="a CG-to-axle distance")
WHEELBASE = Range("m", ge=0.2, le=15.0, label="a wheelbase lf + lr")
CORNER_MASS = Range("kg", ge=0.5, le=5e4, label="a corner mass")
#: I_z / (m lf lr): 1 for two point masses at the axles (eq. 24), 0.8-1.2 for cars.
DYNAMIC_INDEX = Range("-", ge=0.2, le=5.0, label="a dynamic index I_z / (m lf lr)")
#: The static share of the mass on the front axle, lr / (lf + lr): cars 0.4-0.65, trucks
#: and forklifts 0.2-0.8; each axle carries at least 5 % (so an axle-load estimate of the
#: cornering stiffness stays within CORNERING_STIFFNESS_AXLE).
FRONT_AXLE_SHARE = Range("-", ge=0.05, le=0.95, label="a front-axle load share lr / (lf + lr)")

# -- tires --------------------------------------------------------------------------
ASPECT_RATIO = Range("-", ge=0.2, le=1.2)
BELT_THICKNESS = Range("m", ge=5e-4, le=0.05)
BELT_COMPRESSION_MODULUS = Range("N/m^2", ge=1e5, le=2e11)
WHEEL_RADIUS = Range("m", ge=0.02, le=1.0)
BELT_WIDTH = Range("m", ge=0.01, le=1.0)
SIDEWALL_DEFLECTION = Range("-", ge=0.01, le=0.5)
CONTACT_PATCH_LENGTH = Range("m", ge=5e-3, le=1.0, label="a contact-patch length (eq. 29)")
CORNERING_STIFFNESS_TIRE = Range(
    "N/rad", ge=1.0, le=1e7, label="a cornering stiffness per tire (eq. 28)"
)
TIRES_PER_AXLE = Range("-", ge=1, le=8, integer=True)
#: Lateral force per unit vertical load per degree of slip (C_alpha / F_z).
CORNERING_COEFFICIENT = Range("1/deg", ge=0.01, le=1.0, scale=1 / DEG)
#: Per axle. Contains every estimate the other ranges allow (Hewson: 1-8 tires of
#: 1-1e7 N/rad; vertical load: 0.01-1 per degree of a 0.5 kg-95 t axle load), so that an
#: estimate the models do not use is still a valid one.
CORNERING_STIFFNESS_AXLE = Range("N/rad", ge=1.0, le=1e8, label="a cornering stiffness per axle")
#: C_axle / (m_axle g) of the stiffness the models use, per degree: 0.08-0.3 for car and
#: truck tires, higher on lightly loaded ones (the paper's front axle: 0.8).
STIFFNESS_PER_LOAD = Range("1/deg", ge=0.01, le=2.0, scale=1 / DEG)
#: Implied by STIFFNESS_PER_LOAD on both axles (each term of K is at most 100 deg/g).
UNDERSTEER_GRADIENT = Range(
    "deg/g", le=100.0, scale=DEG / GRAVITY, magnitude=True, label="an understeer gradient"
)

# -- grip, CG height and vehicle width ------------------------------------------------
#: Peak friction coefficient μ of tire and road: ice (0.05) to racing slicks (about 1.7).
FRICTION = Range("-", ge=0.05, le=2.0, label="a peak friction coefficient")
#: Height of the CG above the ground.
CG_HEIGHT = Range("m", ge=0.01, le=5.0, label="a CG height")
#: A CG height or none (0: no longitudinal load transfer), as the array record holds it.
CG_HEIGHT_OR_NONE = Range("m", ge=0.0, le=CG_HEIGHT.le, label="a CG height (0: none)")
#: Overall vehicle width (the body, without mirrors; ISO 3888's W).
VEHICLE_WIDTH = Range("m", ge=0.05, le=5.0, label="a vehicle width")
#: The name this range had when the key was documented as the track width.
TRACK_WIDTH = VEHICLE_WIDTH
#: h / (lf + lr): cars about 0.2, trucks and buses up to 0.5, a loaded forklift 0.6.
CG_HEIGHT_TO_WHEELBASE = Range(
    "-", ge=0.0, le=1.0, label="a CG height over wheelbase cg_height / (lf + lr)"
)
#: t / (2 h), the lateral acceleration in g at which a rigid vehicle tips: cars 1.1-1.7,
#: heavy trucks 0.4-0.6.
STATIC_STABILITY_FACTOR = Range(
    "-", ge=0.15, label="a static stability factor width / (2 cg_height)"
)

# -- steering actuator --------------------------------------------------------------
RESISTANCE = Range("ohm", ge=1e-3, le=1e3)
INDUCTANCE = Range("H", ge=1e-6, le=1.0)
TORQUE_CONSTANT = Range("N m/A", ge=1e-3, le=10.0)
BACK_EMF_CONSTANT = Range("V s/rad", ge=1e-3, le=10.0)
ROTOR_INERTIA = Range("kg m^2", ge=1e-8, le=1.0)
VISCOUS_FRICTION = Range("N m s/rad", ge=0.0, le=1.0)
GEAR_STAGE = Range("-", ge=0.1, le=1000.0)
GEAR_STAGES = Range("-", ge=1, le=10, integer=True, label="a number of gear stages")
GEAR_RATIO = Range("-", ge=1.0, le=1e5, label="a total gear ratio")
VOLTAGE_LIMIT = Range("V", ge=1.0, le=1000.0)
STEERING_LIMIT = Range("deg", ge=1.0, le=85.0, scale=DEG)
ELECTRICAL_TIME_CONSTANT = Range("s", ge=1e-6, le=0.1, label="an electrical time constant L/R")
MECHANICAL_TIME_CONSTANT = Range(
    "s", ge=1e-4, le=10.0, label="a mechanical time constant R J / (R b + K_t K_b)"
)
#: K_t / K_b: one constant in SI units (N m/A = V s/rad).
TORQUE_TO_BACK_EMF = Range("-", ge=0.5, le=2.0, label="a ratio K_t / K_b")
MOTOR_GAIN = Range("rad/s/V", ge=0.01, le=1e4, label="a motor speed per volt K_t / (R b + K_t K_b)")
NO_LOAD_SPEED = Range("rad/s", ge=1.0, le=1e4, label="a no-load speed at the voltage limit")
MAX_STEERING_RATE = Range("rad/s", ge=0.01, le=20.0, label="a largest front-wheel steering rate")

# -- gains --------------------------------------------------------------------------
# (the design searches K_p up to 200 and K_r up to 400 s; the engine switches exactly, so
# a gain far above what any loop needs still gives finite figures)
KP = Range("rad/rad", gt=0.0, le=1e4)
YAW_RATE_GAIN = Range("s", ge=0.0, le=1e4)
#: Far above the inner loop's stability limit of any motor the ranges above allow (at most
#: about 1e8 V/rad), which the damping and bandwidth rules search up to.
INNER_GAIN = Range("V/rad", gt=0.0, le=1e12)
#: K_i of a PI outer loop (an integral time K_p / K_i from 1 ms to hours).
INTEGRAL_GAIN = Range("rad/(rad s)", gt=0.0, le=1e4)
#: T_t of back-calculation anti-windup.
TRACKING_TIME = Range("s", ge=1e-4, le=1e4)

# -- simulation ---------------------------------------------------------------------
SPEED = Range("m/s", ge=0.1, le=100.0, label="a speed")
DURATION = Range("s", ge=1e-3, le=1e5)
STEP = Range("s", ge=1e-6, le=1.0)
SAMPLE_RATE = Range("Hz", ge=1.0, le=1e6)
#: A heading step (either sign), at most half a turn.
TARGET = Range("deg", gt=0.0, le=180.0, scale=DEG, magnitude=True)
#: Any heading of a reference series: ten turns either way.
HEADING = Range("deg", le=3600.0, scale=DEG, magnitude=True)

# -- the controller as deployed (headingctl.control.deployment) ----------------------
# A computation delay of whole samples, up to ten thousand (100 s at 100 Hz: far longer
# than any loop the package designs survives). Sensor resolutions and noise levels, 0 for
# none: a motor encoder with at least one count per turn (2π rad at the motor shaft; a
# 12-bit encoder is 2π/4096); a heading sensor resolving 10° or better (a magnetic compass
# reads to 1-2°, a dual-antenna GNSS heading to 0.1-0.3°); heading noise up to 10° rms; gyro
# noise up to 1 rad/s rms (MEMS gyros: 0.005-0.1 °/s/√Hz, so about 0.05-3 °/s rms over a
# 100 Hz-1 kHz bandwidth, a margin of 20 above the noisiest).
DELAY_SAMPLES = Range("samples", ge=0, le=10_000, integer=True)
QUANTIZE_MOTOR_ANGLE = Range("rad", ge=0.0, le=2.0 * math.pi)
QUANTIZE_HEADING = Range("rad", ge=0.0, le=math.radians(10.0))
NOISE_HEADING = Range("rad", ge=0.0, le=math.radians(10.0))
NOISE_YAW_RATE = Range("rad/s", ge=0.0, le=1.0)
#: A seed of numpy's random generator.
SEED = Range("-", ge=0, le=2**63 - 1, integer=True)
