"""Claims of the paper, each checked against a value the library computes.

A claim quotes the paper's value with its location; the computed value comes
from the library, never from this file. The verdict is ``agrees`` when the
two match within the tolerance stated with the claim (chosen from how the
paper prints the number: its digits, or how precisely a value can be read
off one of its figures), ``differs`` otherwise, and ``cannot check`` where
the paper's statement is not a checkable number. A claim about the paper's vehicle
is ``not applicable`` to another one: each claim names the parts of the set-up its
computed value depends on (:attr:`Claim.depends_on`), and where the input's part is
not the paper's, the paper's value says nothing about it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["PARTS", "VERDICTS", "Claim", "judge", "tolerance_text"]

VERDICTS = ("agrees", "differs", "cannot check", "not applicable")

#: The parts of a set-up a claim can depend on, with the paper's table for each.
PARTS = {
    "vehicle": "the vehicle body (mass, lf, lr, yaw inertia; Table 2)",
    "tires": "the tires (Table 3 and the cornering coefficient of Table 4)",
    "actuator": "the steering actuator (Table 1 and section III.A)",
}


@dataclass(frozen=True, slots=True, kw_only=True)
class Claim:
    """One numeric statement of the paper and what headingctl finds.

    Attributes
    ----------
    id : str
        Stable identifier, e.g. ``"eq20-numerator"``.
    section : str
        The paper's section, e.g. ``"III.A"``.
    location : str
        Where the paper's value is printed (table, equation, page text).
    claim : str
        The statement, in words.
    paper_value : float, str or None
        As printed (a number, or the printed text when it is not one number).
    computed_value : float, str or None
        From the library.
    unit : str
    verdict : {"agrees", "differs", "cannot check", "not applicable"}
    note : str
        How it was computed and, where it differs, why and where it would hold.
    tolerance : str
        The agreement criterion used.
    depends_on : tuple of str
        Keys of :data:`PARTS` the computed value depends on (empty: none, e.g. a
        formula).
    """

    id: str
    section: str
    location: str
    claim: str
    paper_value: float | str | None
    computed_value: float | str | None
    unit: str
    verdict: str
    note: str
    tolerance: str
    depends_on: tuple[str, ...] = ("vehicle", "tires", "actuator")

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict {self.verdict!r} is not one of {VERDICTS}")
        unknown = set(self.depends_on) - set(PARTS)
        if unknown:
            raise ValueError(f"depends_on {sorted(unknown)} is not among {list(PARTS)}")

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def judge(paper: float, computed: float, *, rtol: float = 0.0, atol: float = 0.0) -> str:
    """``"agrees"`` if |computed − paper| ≤ max(atol, rtol·|paper|), else ``"differs"``."""
    return "agrees" if abs(computed - paper) <= max(atol, rtol * abs(paper)) else "differs"


def tolerance_text(*, rtol: float = 0.0, atol: float = 0.0, unit: str = "") -> str:
    """The agreement criterion in words: "within 0.5 %", "within 5 % or 0.1 deg".

    A dimensionless absolute tolerance (unit "-" or "") prints as the bare number.
    """
    parts = []
    if rtol:
        parts.append(f"{rtol * 100:g} %")
    if atol:
        parts.append(f"{atol:g}" + ("" if unit in ("", "-") else f" {unit}"))
    return "within " + " or ".join(parts) if parts else "exact"
