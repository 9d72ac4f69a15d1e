"""The exported C code compiled and called from Python, and its object size.

:func:`load` compiles a generated source with the system's C compiler into a shared
library and wraps its update function (ctypes) as a controller with the streaming
controller's interface, so the generated code can be held to the Python reference and
run in the simulated loop (:func:`headingctl.export.inloop.run_in_loop`).
:func:`object_size` compiles it for a target and reads the object's section sizes.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..control.streaming import Command, ControllerStatus, Measurements
from ..errors import HeadingctlError

__all__ = [
    "STRICT_FLAGS",
    "TARGETS",
    "CompileError",
    "CompiledController",
    "ObjectSize",
    "Target",
    "find_compiler",
    "load",
    "object_size",
]

#: The warnings the generated code compiles cleanly under.
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


class CompileError(HeadingctlError):
    """The C compiler refused the generated code (or is missing)."""


@dataclass(frozen=True, slots=True)
class Target:
    """A compiler and the flags of one target.

    Attributes
    ----------
    name : str
    compiler : str
        Executable name.
    flags : tuple of str
    size_tool : str
        binutils ``size`` of the target.
    """

    name: str
    compiler: str
    flags: tuple[str, ...]
    size_tool: str


#: The targets ``export`` reports object sizes for, where their compiler is installed.
TARGETS = (
    Target("host (cc -O2)", "cc", ("-O2",), "size"),
    Target(
        "Cortex-M4F (arm-none-eabi-gcc -O2, hard float)",
        "arm-none-eabi-gcc",
        ("-O2", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"),
        "arm-none-eabi-size",
    ),
    Target("host (clang -O2)", "clang", ("-O2",), "size"),
)


def find_compiler(name: str = "cc") -> str | None:
    """The path of compiler ``name`` (``$CC`` first for ``cc``), or None."""
    if name == "cc" and os.environ.get("CC"):
        found = shutil.which(os.environ["CC"])
        if found:
            return found
    return shutil.which(name)


def _run(cmd: list[str]) -> None:
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=120)
    except OSError as e:
        raise CompileError(f"{cmd[0]}: cannot be run ({e.strerror or e})") from None
    if p.returncode != 0:
        first = (p.stderr or p.stdout).strip().splitlines()
        raise CompileError(f"{' '.join(cmd)} failed: {first[0] if first else p.returncode}")


@dataclass(frozen=True, slots=True)
class ObjectSize:
    """Section sizes of the compiled object [bytes] (``size``'s Berkeley format)."""

    target: str
    command: str
    text: int
    data: int
    bss: int


def object_size(source: str | Path, target: Target = TARGETS[0]) -> ObjectSize | None:
    """Compile ``source`` to an object file for ``target``; its sizes, or None without the tools.

    The compile uses :data:`STRICT_FLAGS` as well, so a size is also a clean compile.
    """
    cc = find_compiler(target.compiler)
    size = shutil.which(target.size_tool)
    if cc is None or size is None:
        return None
    src = Path(source)
    with tempfile.TemporaryDirectory(prefix="headingctl-size-") as tmp:
        obj = Path(tmp) / (src.stem + ".o")
        cmd = [cc, *STRICT_FLAGS, *target.flags, "-c", str(src), "-o", str(obj)]
        _run(cmd)
        out = subprocess.run(
            [size, str(obj)], capture_output=True, text=True, check=True, timeout=60
        ).stdout.splitlines()
    nums = re.findall(r"\d+", out[-1])
    shown = " ".join([Path(cmd[0]).name, *cmd[1:-4], "-c", src.name])
    return ObjectSize(
        target=target.name, command=shown, text=int(nums[0]), data=int(nums[1]), bss=int(nums[2])
    )


def _struct(real: type, names: tuple[str, ...], tail: tuple[tuple[str, type], ...] = ()) -> type:
    return type("S", (ctypes.Structure,), {"_fields_": [(n, real) for n in names] + list(tail)})


@dataclass(slots=True, eq=False)
class CompiledController:
    """The generated C controller, loaded from its shared library.

    ``update`` takes and returns the streaming controller's records, converting the
    measurements to the C precision on the way in and the outputs back to Python
    floats on the way out.
    """

    path: Path
    prefix: str
    precision: str
    _lib: ctypes.CDLL
    _state: ctypes.Structure
    _input: type
    _output: type
    _update: ctypes._CFuncPtr  # type: ignore[name-defined]

    def init(self) -> None:
        """``<prefix>_init(&state)``."""
        getattr(self._lib, f"{self.prefix}_init")(ctypes.byref(self._state))

    @property
    def updates(self) -> int:
        """The state's update counter."""
        return int(self._state.updates)

    @property
    def refused(self) -> int:
        """The state's counter of refused updates."""
        return int(self._state.refused)

    def update(self, m: Measurements) -> Command:
        """``<prefix>_update(&state, &in, &out)``."""
        m = Measurements.of(m)
        inp = self._input(m.heading, m.yaw_rate, m.motor_angle, m.speed, m.reference)
        out = self._output()
        status = self._update(ctypes.byref(self._state), ctypes.byref(inp), ctypes.byref(out))
        if status != out.status:  # pragma: no cover - the generated code returns out->status
            raise CompileError(f"{self.prefix}_update returned {status}, out.status {out.status}")
        return Command(
            motor_voltage=float(out.motor_voltage),
            steering_command=float(out.steering_command),
            status=ControllerStatus(int(out.status)),
        )


def load(
    source: str | Path,
    *,
    prefix: str,
    precision: str,
    workdir: str | Path | None = None,
    compiler: str = "cc",
    flags: tuple[str, ...] = ("-O2",),
) -> CompiledController:
    """Compile the generated ``source`` into a shared library and load it.

    Parameters
    ----------
    source : path
        ``<prefix>.c`` (its header beside it).
    prefix, precision : str
        As given to ``export``.
    workdir : path, optional
        Where the library is built (default: a new temporary folder, left for the
        process's lifetime, since the library stays loaded).
    compiler : str
        ``cc`` (``$CC`` if set) or another compiler's name.
    flags : tuple of str
        Besides :data:`STRICT_FLAGS`, ``-shared -fPIC`` and ``-lm``.

    Raises
    ------
    CompileError
        No such compiler, or the code does not compile cleanly.
    """
    cc = find_compiler(compiler)
    if cc is None:
        raise CompileError(f"no C compiler {compiler!r} found")
    src = Path(source)
    out_dir = (
        Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="headingctl-lib-"))
    )
    lib_path = out_dir / f"lib{src.stem}.so"
    _run([cc, *STRICT_FLAGS, *flags, "-shared", "-fPIC", str(src), "-o", str(lib_path), "-lm"])
    lib = ctypes.CDLL(str(lib_path))
    real = ctypes.c_double if precision == "double" else ctypes.c_float
    In = _struct(real, ("heading", "yaw_rate", "motor_angle", "speed", "reference"))
    Out = _struct(real, ("motor_voltage", "steering_command"), (("status", ctypes.c_int32),))
    State = type(
        "State",
        (ctypes.Structure,),
        {"_fields_": [("updates", ctypes.c_uint32), ("refused", ctypes.c_uint32)]},
    )
    fn = getattr(lib, f"{prefix}_update")
    fn.argtypes = [ctypes.POINTER(State), ctypes.POINTER(In), ctypes.POINTER(Out)]
    fn.restype = ctypes.c_int32
    getattr(lib, f"{prefix}_init").argtypes = [ctypes.POINTER(State)]
    c = CompiledController(
        path=lib_path,
        prefix=prefix,
        precision=precision,
        _lib=lib,
        _state=State(),
        _input=In,
        _output=Out,
        _update=fn,
    )
    c.init()
    return c
