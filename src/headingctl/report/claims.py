"""Claims of the paper, each checked against a value the library computes.

A claim quotes the paper's value with its location; the computed value comes
from the library, never from this file. The verdict is ``agrees`` when the
two match within the tolerance stated with the claim (chosen from how the
paper prints the number: its digits, or how precisely a value can be read
off one of its figures), ``differs`` otherwise, and ``cannot check`` where
the paper's statement is not a checkable number.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["VERDICTS", "Claim", "judge"]

VERDICTS = ("agrees", "differs", "cannot check")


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
    verdict : {"agrees", "differs", "cannot check"}
    note : str
        How it was computed and, where it differs, why and where it would hold.
    tolerance : str
        The agreement criterion used.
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

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict {self.verdict!r} is not one of {VERDICTS}")

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def judge(paper: float, computed: float, *, rtol: float = 0.0, atol: float = 0.0) -> str:
    """``"agrees"`` if |computed − paper| ≤ max(atol, rtol·|paper|), else ``"differs"``."""
    return "agrees" if abs(computed - paper) <= max(atol, rtol * abs(paper)) else "differs"


def tolerance_text(*, rtol: float = 0.0, atol: float = 0.0, unit: str = "") -> str:
    parts = []
    if rtol:
        parts.append(f"{rtol * 100:g} %")
    if atol:
        parts.append(f"{atol:g} {unit}".strip())
    return "within " + " or ".join(parts) if parts else "exact"
