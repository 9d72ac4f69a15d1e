"""Immutable linear-system records: state space and monic transfer functions.

python-control objects are available on request (:meth:`StateSpace.to_control`,
:meth:`TransferFunction.to_control`) and are never needed otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["StateSpace", "TransferFunction"]


def _frozen(a: Any, ndim: int) -> np.ndarray:
    arr = np.array(a, dtype=float, ndmin=ndim)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, kw_only=True)
class TransferFunction:
    """A SISO transfer function num(s)/den(s) with a monic denominator.

    Attributes
    ----------
    num, den : numpy.ndarray
        Polynomial coefficients, highest power first; ``den[0] == 1``.
    """

    num: np.ndarray
    den: np.ndarray

    def __post_init__(self) -> None:
        num = np.trim_zeros(_frozen(self.num, 1), "f")
        den = np.trim_zeros(_frozen(self.den, 1), "f")
        if den.size == 0 or not np.all(np.isfinite(den)) or not np.all(np.isfinite(num)):
            raise ValueError("transfer function coefficients must be finite, den non-zero")
        lead = den[0]
        num = num / lead if num.size else np.zeros(1)
        den = den / lead
        object.__setattr__(self, "num", _frozen(num, 1))
        object.__setattr__(self, "den", _frozen(den, 1))

    @property
    def poles(self) -> np.ndarray:
        """Roots of the denominator, sorted by real part then imaginary part."""
        return _sorted_roots(self.den)

    @property
    def zeros(self) -> np.ndarray:
        """Roots of the numerator."""
        return _sorted_roots(self.num)

    def __call__(self, s: complex | np.ndarray) -> Any:
        """Evaluate at complex frequency ``s``."""
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def scaled(self, k: float) -> TransferFunction:
        """k · G(s)."""
        return TransferFunction(num=k * self.num, den=self.den)

    def integrated(self) -> TransferFunction:
        """G(s)/s."""
        return TransferFunction(num=self.num, den=np.append(self.den, 0.0))

    def to_control(self) -> Any:
        """The same system as a ``control.TransferFunction`` (needs python-control)."""
        import control

        return control.tf(self.num.tolist(), self.den.tolist())

    def as_dict(self) -> dict[str, list[float]]:
        """``{"num": [...], "den": [...]}``, highest power first."""
        return {"num": self.num.tolist(), "den": self.den.tolist()}


def _sorted_roots(p: np.ndarray) -> np.ndarray:
    r = np.roots(p) if p.size > 1 else np.zeros(0, dtype=complex)
    r = np.asarray(r, dtype=complex)
    return r[np.lexsort((r.imag, r.real))]


@dataclass(frozen=True, slots=True, kw_only=True)
class StateSpace:
    """ẋ = A x + B u, y = C x + D u, with named states, inputs and outputs."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    def __post_init__(self) -> None:
        for name in ("A", "B", "C", "D"):
            object.__setattr__(self, name, _frozen(getattr(self, name), 2))
        n, m, p = len(self.states), len(self.inputs), len(self.outputs)
        shapes = {"A": (n, n), "B": (n, m), "C": (p, n), "D": (p, m)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, expected {shape}")

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of A, sorted."""
        return _sorted_roots(np.poly(self.A)) if self.A.size else np.zeros(0, dtype=complex)

    def transfer_function(self, output: int = 0, input: int = 0) -> TransferFunction:
        """The SISO transfer function from one input to one output.

        Uses ``scipy.signal.ss2tf`` (the characteristic polynomial of A and
        the numerator by the determinant identity).
        """
        from scipy.signal import ss2tf

        num, den = ss2tf(
            self.A, self.B, self.C[output : output + 1], self.D[output : output + 1], input=input
        )
        return TransferFunction(num=num[0], den=den)

    def to_control(self) -> Any:
        """The same system as a ``control.StateSpace`` (needs python-control)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D)

    def as_dict(self) -> dict[str, Any]:
        """Matrices as nested lists and the state names."""
        return {
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "states": list(self.states),
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
        }
