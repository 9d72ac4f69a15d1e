"""A controller described over measured signals: the form every controller gives itself in.

A controller of the heading loop has internal states x_c (none for a proportional
law; an integrator for PI; a filter state …), reads measured signals m (the
reference, the heading, the yaw rate, the actuator's measured position …) and drives
K saturated channels in cascade order, the last of which is the actuator's input:

    ẋ_c = A x_c + B m + E q                                  (C1)
    p_k = C_k x_c + D_k m + Σ_{j<k} F_kj q_j,  q_k = sat(p_k, ±λ_k)   (C2)

for S scenarios at once (every array has a leading scenario axis). :class:`ControlLaw`
holds these matrices; the loop assembly maps each measured signal to its row over the
loop's state, and an exported controller (C code, a streaming controller) evaluates
(C1)-(C2) on measurements. The term E q lets a state see the *limited* outputs, which is
what back-calculation anti-windup needs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..errors import ParameterError

__all__ = ["ControlContext", "ControlLaw", "Controller"]


@dataclass(frozen=True, slots=True)
class ControlContext:
    """What a controller may know of the loop it is put in (S scenarios).

    Attributes
    ----------
    size : int
        Number of scenarios S.
    measurable : tuple of str
        Signals that can be measured in this loop (``reference``, ``heading``,
        ``yaw_rate``, and the actuator's position, e.g. ``motor_angle``).
    steering_limit : ndarray, shape (S,) [rad]
        Front-wheel angle limit ±δ_max.
    actuator_input : str
        The signal the last channel drives (``"motor_voltage"``, ``"steering_angle"``).
    input_limit : ndarray, shape (S,)
        Its limit, in its unit.
    position : str or None
        The measured position to close an inner loop on (``None``: the actuator needs
        none, and the steering command drives it directly).
    position_scale : ndarray, shape (S,)
        Measured position per radian of steering (the gear ratio N).
    """

    size: int
    measurable: tuple[str, ...]
    steering_limit: np.ndarray
    actuator_input: str
    input_limit: np.ndarray
    position: str | None
    position_scale: np.ndarray


@dataclass(frozen=True, slots=True)
class ControlLaw:
    """Matrices of (C1)-(C2) for S scenarios.

    Attributes
    ----------
    states : tuple of str
        x_c's names (n_c of them).
    measured : tuple of str
        m's names (n_m), each one of :attr:`ControlContext.measurable`.
    channels : tuple of str
        The K channels' names in cascade order; the last drives the actuator.
    A : ndarray, shape (S, n_c, n_c)
    B : ndarray, shape (S, n_c, n_m)
    E : ndarray, shape (S, n_c, K)
    C : ndarray, shape (S, K, n_c)
    D : ndarray, shape (S, K, n_m)
    F : ndarray, shape (S, K, K)
        Strictly lower triangular.
    limits : ndarray, shape (S, K)
        λ_k > 0 (``inf`` for an unlimited channel).
    """

    states: tuple[str, ...]
    measured: tuple[str, ...]
    channels: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    limits: np.ndarray

    def __post_init__(self) -> None:
        S = self.limits.shape[0]
        nc, nm, K = len(self.states), len(self.measured), len(self.channels)
        shapes = {
            "A": (S, nc, nc),
            "B": (S, nc, nm),
            "E": (S, nc, K),
            "C": (S, K, nc),
            "D": (S, K, nm),
            "F": (S, K, K),
            "limits": (S, K),
        }
        for name, shape in shapes.items():
            a = getattr(self, name)
            if a.shape != shape:
                raise ParameterError(f"ControlLaw.{name}", a.shape, f"shape {shape}")
        if K == 0:
            raise ParameterError("ControlLaw.channels", self.channels, "at least one channel")
        if np.any(np.triu(self.F) != 0.0):
            raise ParameterError(
                "ControlLaw.F",
                "a coupling to a later channel",
                "strictly lower triangular (channels in cascade order)",
            )

    @property
    def size(self) -> int:
        """Number of scenarios S."""
        return int(self.limits.shape[0])

    def outputs(self, x: np.ndarray, m: np.ndarray) -> np.ndarray:
        """The limited channel outputs q (S, K) for states x (S, n_c) and measurements m (S, n_m).

        Evaluates (C2) in cascade order; the reference implementation an exported
        controller is held to.
        """
        S, K = self.limits.shape
        q = np.zeros((S, K))
        for k in range(K):
            p = (
                np.einsum("sc,sc->s", self.C[:, k], x)
                + np.einsum("sm,sm->s", self.D[:, k], m)
                + np.einsum("sj,sj->s", self.F[:, k, :k], q[:, :k])
            )
            q[:, k] = np.clip(p, -self.limits[:, k], self.limits[:, k])
        return q


class Controller(Protocol):
    """A controller: a name, a description of itself, and its law in a given loop.

    Gains may be scalars or arrays of shape (S,) to run S scenarios at once.
    """

    name: str

    def law(self, context: ControlContext) -> ControlLaw:
        """(C1)-(C2) for the loop described by ``context``."""
        ...

    def describe(self) -> dict[str, Any]:
        """The controller's kind and gains, for outputs (JSON-able)."""
        ...
