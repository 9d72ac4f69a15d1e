"""How far the exported C code may be from the Python controller: a forward error bound.

The C code runs the operations of :meth:`~headingctl.control.streaming.StreamingLaw.evaluate`
in the same order, in a precision with unit roundoff u (2^-24 for ``float``, 2^-53
for ``double``). Each operation's result is the exact one times (1 + δ), |δ| ≤ u
(IEEE 754, round to nearest), and every input and constant is rounded once on its way
in. Carried through the update to first order in u:

- an input x: e_x = u |x|; a constant c written into the code: e_c = u |c|;
- the interpolated speed segment (:func:`_interp_error`): the subtraction v − x_j,
  the product with the slope, the sum with y_j, each with the errors of its operands,
  and for a log-linear gain exp, assumed good to 2 ulp (4u relative; glibc documents
  1 ulp for exp and expf, C99 prescribes nothing);
- a coefficient c = c_0 + Σ f_i g_i: the errors of the gains times |f_i|, plus one
  rounding per operation;
- a term t = c x: e_t = |c| e_x + |x| e_c + u |t|;
- a channel's sum of n terms: Σ e_t + (n − 1) u Σ |t| (recursive summation);
- the limit: clamp(p, λ) moves by at most max(e_p, e_λ), so e_q = max(e_p, u λ);
- a channel read by a later one passes e_q on as the error of its source.

The terms of second order in u are below 2 N u of the first-order bound, N the number
of operations (fewer than 64 here), and are covered by that factor. The bound of the C
code against the Python reference adds the two roundings: the C code's (u of its
precision) and the reference's own (u = 2^-53).
"""

from __future__ import annotations

import math

from ..control.streaming import GainTable, Measurements, StreamingLaw, interpolate

__all__ = ["UNIT_ROUNDOFF", "output_error_bound", "reference_bound"]

#: Unit roundoff of each precision.
UNIT_ROUNDOFF = {"double": 2.0**-53, "float": 2.0**-24}
#: exp's error allowed, in ulp (one ulp is at most 2u of the value).
EXP_ULP = 2.0
#: Operations of an update, at most (second-order factor 1 + 2 N u).
MAX_OPERATIONS = 64


def _interp_error(table: GainTable, v: float, u: float) -> dict[str, float]:
    """Absolute error bound of each scheduled gain at speed ``v`` in unit roundoff ``u``."""
    x = table.speeds
    n = len(x)
    g = interpolate(table, v)
    out = {}
    if v >= x[-1] or v < x[0]:
        j, inside = (n - 1 if v >= x[-1] else 0), False
    else:
        j = max(i for i in range(n) if x[i] <= v)
        inside = x[j] != v
    for sg in table.gains:
        y0 = sg.values[j]
        if not inside:
            # an end or a knot: the value as written; the rounded speed may land on a
            # neighbouring segment, which moves the result by at most slope × e_v
            near = [abs(s) for s in sg.slopes[max(j - 1, 0) : j + 1]] or [0.0]
            e_y = u * abs(y0) + max(near) * (u * abs(v) + u * abs(x[j]))
        else:
            s = sg.slopes[j]
            dv = v - x[j]
            # the rounded speed and knot may also pick a neighbouring segment: the
            # interpolant is continuous, so the steepest of the three bounds the move
            s_max = max(abs(t) for t in sg.slopes[max(j - 1, 0) : j + 2])
            e_dv = u * abs(v) + u * abs(x[j]) + u * abs(dv)
            e_s = u * abs(s) + 4 * UNIT_ROUNDOFF["double"] * abs(s)  # written, computed
            m = s * dv
            e_m = s_max * e_dv + abs(dv) * e_s + u * abs(m)
            e_y = e_m + u * abs(y0) + u * abs(m + y0)
        if sg.rule == "log-linear":
            k = g[sg.name]
            out[sg.name] = k * (e_y * (1.0 + e_y)) + 2.0 * EXP_ULP * u * k
        else:
            out[sg.name] = e_y
    return out


def output_error_bound(law: StreamingLaw, m: Measurements, u: float) -> dict[str, float]:
    """Bound on |computed − exact| of each channel for one update in unit roundoff ``u``.

    Parameters
    ----------
    law : StreamingLaw
    m : Measurements
        An update whose status is OK (finite inputs, speed within the schedule).
    u : float
        The unit roundoff of the arithmetic (:data:`UNIT_ROUNDOFF`).

    Returns
    -------
    dict of str to float
        Channel name → bound, in the channel's unit.
    """
    values = {
        name: getattr(m, name)
        for name in ("heading", "yaw_rate", "motor_angle", "speed", "reference")
    }
    errors = {name: u * abs(x) for name, x in values.items()}
    gains: dict[str, float] = {}
    gain_err: dict[str, float] = {}
    if law.table is not None:
        gains = interpolate(law.table, m.speed)
        gain_err = _interp_error(law.table, m.speed, u)
    out = {}
    for ch in law.channels:
        p, total_abs, e_p = 0.0, 0.0, 0.0
        for t in ch.terms:
            c = t.constant
            e_c = u * abs(t.constant) if t.constant != 0.0 else 0.0
            for name, f in t.scheduled:
                fg = f * gains[name]
                e_c += abs(f) * gain_err[name]
                if abs(f) != 1.0:
                    e_c += 2 * u * abs(fg)  # f written, f × g rounded
                if c != 0.0:
                    e_c += u * abs(c + fg)  # the sum rounded
                c = c + fg
            x = values[t.source]
            term = c * x
            e_p += abs(c) * errors[t.source] + abs(x) * e_c + u * abs(term)
            total_abs += abs(term)
            p += term
        e_p += (len(ch.terms) - 1) * u * total_abs
        q = ch.limit if p > ch.limit else (-ch.limit if p < -ch.limit else p)
        e_q = max(e_p, u * ch.limit) if math.isfinite(ch.limit) else e_p
        values[ch.name], errors[ch.name] = q, e_q
        out[ch.name] = e_q * (1.0 + 2 * MAX_OPERATIONS * u)
    return out


def reference_bound(law: StreamingLaw, m: Measurements, precision: str) -> dict[str, float]:
    """Bound on |C code − Python reference| of each channel: both roundings added."""
    a = output_error_bound(law, m, UNIT_ROUNDOFF[precision])
    b = output_error_bound(law, m, UNIT_ROUNDOFF["double"])
    return {k: a[k] + b[k] for k in a}
