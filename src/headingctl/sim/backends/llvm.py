"""The fast path's code-generation tricks below numba: each kept only where it pays.

Each trick here was measured with and without it, in the same run, on the benchmark of
``benchmarks/bench_batch.py`` (the figures are in ``benchmarks/README.md``); what did not
pay was removed. :data:`TRICKS` names the ones in use; the environment variable
``HEADINGCTL_FAST_TRICKS`` (a comma-separated subset, or ``none``) overrides it, for
measuring them again (``benchmarks/bench_tricks.py``). The fast kernel's compiled code
is cached per set of tricks.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator

import numba
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

__all__ = ["AVAILABLE", "TRICKS", "aligned_frame", "compiling", "select"]

#: Every trick this module knows.
AVAILABLE = frozenset({"freeze", "slp", "aligned_frame"})
#: The tricks in use (see the module docstring). Measured with ``bench_tricks.py`` on the
#: project's 2-core AMD EPYC machine (benchmarks/README.md): the SLP vectoriser pays (9 %);
#: ``freeze`` (private llvmlite API) and ``aligned_frame`` do not there, so they are off.
TRICKS: frozenset[str] = frozenset({"slp"})

_env = os.environ.get("HEADINGCTL_FAST_TRICKS")
if _env is not None:
    TRICKS = (
        frozenset()
        if _env.strip() in ("", "none")
        else frozenset(t.strip() for t in _env.split(","))
    )
    if not TRICKS <= AVAILABLE:
        raise ValueError(
            f"HEADINGCTL_FAST_TRICKS: {sorted(TRICKS - AVAILABLE)} not among {sorted(AVAILABLE)}"
        )


class _Freeze(ir.instructions.Instruction):
    """LLVM's ``freeze``, which llvmlite's IR builder does not offer."""

    def descr(self, buf):  # type: ignore[no-untyped-def]  # pragma: no cover - codegen
        (v,) = self.operands
        buf.append(f"freeze {v.type} {v.get_reference()}\n")


def _frozen(builder: ir.IRBuilder, value: ir.Value) -> ir.Value:
    """``freeze value``, or the value itself where llvmlite's builder cannot insert one."""
    insert = getattr(builder, "_insert", None)  # private to llvmlite: it may go
    if insert is None:  # pragma: no cover - a later llvmlite
        return value
    fr = _Freeze(builder.block, value.type, "freeze", [value])
    insert(fr)
    return fr


@intrinsic
def select(typingctx, cond, a, b):  # type: ignore[no-untyped-def]  # pragma: no cover
    """``a if cond else b`` for float64 as one LLVM ``select`` (no branch).

    numba lowers a conditional expression to a branch; a select keeps the fast path's
    lane loops free of control flow, which lets LLVM pack lanes into SIMD registers.
    Both arms are evaluated.

    With the ``freeze`` trick the result is frozen (``freeze`` is the identity on any
    defined value, which all of ours are). Without it, LLVM's code generator turns
    "store (select c, x, (load p)), p" — every accumulator update of a lane loop — into a
    masked store, which AMD's Zen cores execute as dozens of micro-operations. The freeze
    hides the load from that fold and costs no instruction.
    """
    sig = types.float64(types.boolean, types.float64, types.float64)
    freeze = "freeze" in TRICKS

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        c, x, y = args
        s = builder.select(c, x, y)
        return _frozen(builder, s) if freeze else s

    return sig, codegen


@intrinsic
def aligned_frame(typingctx):  # type: ignore[no-untyped-def]  # pragma: no cover
    """With ``aligned_frame``: align the calling function's stack frame to 64 bytes.

    The caller's stack pointer is only 16-byte aligned, and where it falls within a
    cache line depends on the chain of calls above; the lane loops spill vectors to the
    frame, and a spill slot straddling two cache lines costs time. A 64-byte-aligned slot
    makes LLVM realign the frame on entry; the slot's address goes to an empty inline
    ``asm``, which keeps it from being optimised away. Without the trick: no code.
    """
    sig = types.none()
    on = "aligned_frame" in TRICKS

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        if on:
            slot = builder.alloca(ir.IntType(8))
            slot.align = 64
            builder.asm(
                ir.FunctionType(ir.VoidType(), [slot.type]), "", "r", [slot], side_effect=True
            )
        return context.get_dummy_value()

    return sig, codegen


_SLP_LOCK = threading.Lock()


@contextlib.contextmanager
def compiling() -> Iterator[None]:
    """Around the fast kernel's compilation: LLVM's SLP vectoriser on, with ``slp``.

    numba leaves the superword-level-parallelism pass off by default; the lane loops are
    vectorised by the loop vectoriser, and the SLP pass packs what that leaves in scalar
    form. numba reads the setting whenever it builds a pass pipeline, for the whole
    process, so it is switched on for the compilation only, one compilation at a time; a
    kernel loaded from numba's cache was compiled this way already.
    """
    if "slp" not in TRICKS:
        yield
        return
    with _SLP_LOCK:
        old = numba.config.SLP_VECTORIZE
        numba.config.SLP_VECTORIZE = 1
        try:
            yield
        finally:
            numba.config.SLP_VECTORIZE = old
