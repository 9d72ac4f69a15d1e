"""The FastAPI application of the live tuner: the page, the JSON API and its bounds.

Every request body is read whole (up to the endpoint's size cap) and checked by
:func:`headingctl.web.validation.parse_body` and the library's records; a bad value is
a 422 naming the field, the value and the range (never a 500: the checks are complete,
which the tests fuzz). The work is bounded per request (:class:`~.service.Caps`) and
across requests by two limiters: simulations and the other quick computations run in
threads, at most ``simulate_running`` at once with ``simulate_waiting`` more queued; a
design runs in the design worker process, one at a time with one queued; a request
beyond a limiter's queue gets 429 with ``Retry-After: 1``. A design whose client goes away
is stopped: the server looks every 50 ms, and kills the worker process.
"""

from __future__ import annotations

import dataclasses
import secrets
import threading
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from importlib.resources import files
from typing import Any

import anyio
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response, StreamingResponse

from .. import __version__
from ..paper import paper_setup
from ..params import Setup
from ..ranges import show
from . import service
from .service import CAPS, Caps, capture_warnings
from .validation import ApiError, Field, item, json_schema, parse_body
from .worker import DesignCancelledError, DesignTimeoutError, DesignWorker, WorkerDiedError

__all__ = ["Limiter", "VehicleStore", "create_app"]

#: The page's files (served from the package, never from a path a client names).
STATIC = {
    "index.html": "text/html; charset=utf-8",
    "app.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
}
#: The page loads nothing from anywhere else (no CDN, no network).
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)


class Limiter:
    """At most ``running`` requests compute at once, ``waiting`` more wait; others get 429.

    Parameters
    ----------
    what : str
        What it limits, for the 429 message ("simulations").
    running, waiting : int
    """

    def __init__(self, what: str, running: int, waiting: int) -> None:
        self.what = what
        self.max_running = running
        self.max_waiting = waiting
        self.running = 0
        self.waiting = 0
        self.refused = 0
        self._sem: anyio.Semaphore | None = None
        self._loop: Any = None

    def _semaphore(self) -> anyio.Semaphore:
        import asyncio

        loop = asyncio.get_running_loop()  # a semaphore belongs to one event loop
        if self._sem is None or self._loop is not loop:
            self._sem, self._loop = anyio.Semaphore(self.max_running), loop
        return self._sem

    @asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        """A turn to compute; :class:`ApiError` 429 if the queue is full."""
        sem = self._semaphore()
        if sem.value == 0 and self.waiting >= self.max_waiting:
            self.refused += 1
            raise ApiError(
                [
                    item(
                        "body",
                        None,
                        "a moment later",
                        kind="busy",
                        msg=f"busy: {self.max_running} {self.what} running and {self.waiting} "
                        f"waiting already (the server's cap); try again in a moment",
                    )
                ],
                status=429,
                headers={"Retry-After": "1"},
            )
        self.waiting += 1
        try:
            await sem.acquire()
        finally:
            self.waiting -= 1
        self.running += 1
        try:
            yield
        finally:
            self.running -= 1
            sem.release()

    def status(self) -> dict[str, int]:
        return {
            "max_running": self.max_running,
            "max_waiting": self.max_waiting,
            "running": self.running,
            "waiting": self.waiting,
            "refused": self.refused,
        }


class VehicleStore:
    """The vehicle the server started with, and uploaded ones, in memory only.

    An upload gets a random id; the last ``keep`` uploads are kept (the oldest dropped
    beyond). Nothing is written to disk.
    """

    def __init__(self, start: Setup, keep: int) -> None:
        self.start = start
        self.keep = keep
        self._kept: OrderedDict[str, Setup] = OrderedDict()
        self._lock = threading.Lock()

    def add(self, setup: Setup) -> str:
        vid = secrets.token_urlsafe(9)
        with self._lock:
            self._kept[vid] = setup
            while len(self._kept) > self.keep:
                self._kept.popitem(last=False)
        return vid

    def get(self, vid: str | None, *, where: str = "body") -> Setup:
        if vid is None:
            return self.start
        with self._lock:
            s = self._kept.get(vid)
            if s is not None:
                self._kept.move_to_end(vid)
                return s
        raise ApiError(
            [
                item(
                    "vehicle",
                    vid,
                    "the id of a vehicle uploaded to this server (POST /vehicle)",
                    where=where,
                    msg=f"vehicle = {show(vid)}: no such vehicle on this server (the "
                    f"last {self.keep} uploads are kept in memory; upload it again)",
                )
            ]
        )


class BodyLimit:
    """ASGI middleware: read a request's body whole, refusing (413) one above the cap."""

    def __init__(self, app: Any, caps: Caps) -> None:
        self.app = app
        self.caps = caps

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")
        cap = self.caps.vehicle_body if path == "/vehicle" else self.caps.body
        length = dict(scope.get("headers") or []).get(b"content-length", b"")
        if length.isdigit() and int(length) > cap:
            await self._refuse(scope, send, int(length), cap, path)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return  # the client left before sending its body
            body = message.get("body", b"")
            size += len(body)
            if size > cap:
                await self._refuse(scope, send, size, cap, path)
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        whole = b"".join(chunks)
        replayed = False

        async def replay() -> Any:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": whole, "more_body": False}
            return await receive()  # then the client's own messages (a disconnect)

        await self.app(scope, replay, send)

    @staticmethod
    async def _refuse(scope: Any, send: Any, size: int, cap: int, path: str) -> None:
        detail = [
            item(
                "body",
                f"<{size} bytes>",
                f"a body of at most {cap} bytes",
                kind="too_large",
                msg=f"body: {size} bytes or more, above the cap of {cap} bytes for {path}",
            )
        ]
        await JSONResponse({"detail": detail}, status_code=413, headers={"Connection": "close"})(
            scope, None, send
        )


def _description(caps: Caps) -> str:
    return f"""
The JSON API of `headingctl serve`, the live tuner (its page is at `/`). Every number is
SI (angles in radians) except where a field's name says otherwise (`target_deg`).

**Bodies.** A JSON object of the fields listed for the endpoint: an unknown field, a value
of the wrong kind (a string for a number, `NaN`), a value out of its range, or fields that
contradict each other (the command line's rules) are refused with **422** and a `detail`
list whose items name the field: `{{"loc": ["body", "kp"], "field": "kp", "value": "abc",
"allowed": "a finite number in (0, 10000] rad/rad", "msg": "kp = \\"abc\\": must be a finite
number in (0, 10000] rad/rad", "type": "value_error"}}` (`msg` is the line the command line
prints). `null` means "not given". A body above **{caps.body // 1024} KiB**
(**{caps.vehicle_body // 1024} KiB** for `POST /vehicle`) is refused with **413**.

**Caps per request.** A run of at most **{caps.duration:g} s** and **{caps.steps}** output
steps (duration / step); at most **{caps.runs}** runs per `/simulate` (`compare`); at most
**{caps.speeds}** design speeds and **{caps.samples}** robustness samples per `/design`; an
uploaded parameter file of at most **{caps.vehicle_text // 1024} K** characters; the last
**{caps.vehicles}** uploads are kept (in memory only).

**At once.** At most **{caps.simulate_running}** simulations (and bounds, inner-loop figures,
CSV and gain files, uploads) compute at once and **{caps.simulate_waiting}** more wait their
turn; at most **{caps.design_running}** design runs and **{caps.design_waiting}** waits. A
request beyond that gets **429** with `Retry-After: 1`.

**Designs** run in a worker process of their own. When the client goes away (the page
starts another design, the tab closes), the server notices within 50 ms and kills that
process: the design is cancelled, and the next one starts a fresh worker (whose first
design loads the batch engine again: a few seconds). A design running longer than
{caps.design_seconds:g} s is stopped (503).

**Signals.** `/simulate` answers what `headingctl simulate --json` prints and, with each run,
`signals`: {service.DECIMATION.format(rows=caps.plot_rows, half=caps.plot_rows // 2)}.
"""


def _body(fields: tuple[Field, ...], title: str) -> dict[str, Any]:
    return {
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": json_schema(fields, title)}},
        }
    }


_ERRORS: dict[int | str, dict[str, Any]] = {
    422: {"description": "A bad value: `detail` names the field, its value and the range"},
    413: {"description": "The body is above the size cap"},
    429: {"description": "Too many requests at once (Retry-After: 1)"},
}


def create_app(setup: Setup | None = None, *, caps: Caps = CAPS, warm: bool = True) -> FastAPI:
    """The live tuner's application.

    Parameters
    ----------
    setup : Setup, optional
        The vehicle (``--vehicle``); the paper's by default.
    caps : Caps
        The bounds on the work (see :class:`~headingctl.web.service.Caps`).
    warm : bool
        Run one simulation when the server starts, so that the first slider move finds
        the compiled kernels loaded.
    """
    store = VehicleStore(setup if setup is not None else paper_setup(), caps.vehicles)
    quick = Limiter("simulations", caps.simulate_running, caps.simulate_waiting)
    designs = Limiter("designs", caps.design_running, caps.design_waiting)
    worker = DesignWorker()
    pages = {name: files("headingctl.web").joinpath("static", name).read_bytes() for name in STATIC}

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if warm:
            await anyio.to_thread.run_sync(
                lambda: service.simulate_doc(store.start, {"speed": 4.0, "kp": 0.8}, caps)
            )
        try:
            yield
        finally:
            worker.stop()

    app = FastAPI(
        title="headingctl live tuner",
        version=__version__,
        description=_description(caps),
        lifespan=lifespan,
        redoc_url=None,
    )
    app.add_middleware(BodyLimit, caps=caps)
    app.state.worker = worker
    app.state.store = store
    app.state.limiters = {"simulate": quick, "design": designs}

    @app.exception_handler(ApiError)
    async def api_error(request: Request, e: ApiError) -> JSONResponse:
        return JSONResponse({"detail": e.items}, status_code=e.status, headers=e.headers)

    @app.exception_handler(RequestValidationError)
    async def framework_error(request: Request, e: RequestValidationError) -> JSONResponse:
        # (no route declares parameters FastAPI checks; kept to the same shape all the same)
        items = [
            item(
                str(err.get("loc", ["body"])[-1]),
                err.get("input"),
                err.get("msg", ""),
                msg=f"{err.get('loc')}: {err.get('msg')}",
            )
            for err in e.errors()
        ]
        return JSONResponse({"detail": items}, status_code=422)

    async def checked(request: Request, fields: tuple[Field, ...]) -> tuple[Setup, dict]:
        given = parse_body(await request.body(), fields)
        return store.get(given.pop("vehicle", None)), given

    async def compute(fn: Callable[[], Any]) -> tuple[Any, list[str]]:
        def run() -> tuple[Any, list[str]]:
            with capture_warnings() as caught:
                return fn(), caught

        async with quick.slot():
            return await anyio.to_thread.run_sync(run)

    # -- the page ---------------------------------------------------------------------

    def static(name: str) -> Response:
        return Response(
            pages[name],
            media_type=STATIC[name],
            headers={
                "Cache-Control": "no-cache",
                "Content-Security-Policy": CSP,
                "X-Content-Type-Options": "nosniff",
            },
        )

    @app.get("/", include_in_schema=False)
    async def index() -> Response:
        return static("index.html")

    @app.get("/static/{name}", include_in_schema=False)
    async def static_file(name: str) -> Response:
        if name not in STATIC or name == "index.html":
            return JSONResponse(
                {
                    "detail": [
                        item(
                            "name",
                            name,
                            ", ".join(n for n in STATIC if n != "index.html"),
                            msg=f"/static/{name}: no such file",
                        )
                    ]
                },
                status_code=404,
            )
        return static(name)

    # -- the vehicle ------------------------------------------------------------------

    @app.get("/vehicle", summary="The vehicle in use", responses=_ERRORS)
    async def get_vehicle(vehicle: str | None = None) -> JSONResponse:
        """The vehicle the server started with (or, with `?vehicle=ID`, an uploaded one):
        its source, identified figures (`headingctl identify --json`), the inner gain's
        default and stability limit, μ, and the plants and actuators offered."""
        if vehicle is not None and len(vehicle) > 64:
            raise ApiError(
                [item("vehicle", vehicle, "an id of at most 64 characters", where="query")]
            )
        s = store.get(vehicle, where="query")
        doc, _ = await compute(lambda: service.vehicle_doc(s, vehicle))
        return JSONResponse(doc)

    @app.post(
        "/vehicle",
        summary="Upload a parameter file",
        responses=_ERRORS,
        openapi_extra=_body(service.VEHICLE_FIELDS, "VehicleUpload"),
    )
    async def post_vehicle(request: Request) -> JSONResponse:
        """A parameter file's text (TOML), checked as `--vehicle FILE` is (the error names
        the file and the key); kept in memory, never written to disk. Answers `GET
        /vehicle` for it, with its `id` for the other requests' `vehicle` field."""
        given = parse_body(await request.body(), service.VEHICLE_FIELDS)

        def parse() -> dict[str, Any]:
            s = service.upload_setup(given)
            return service.vehicle_doc(s, store.add(s))

        doc, caught = await compute(parse)
        return JSONResponse({**doc, "warnings": caught})

    # -- simulate ---------------------------------------------------------------------

    @app.post(
        "/simulate",
        summary="Simulate the loop (simulate --json)",
        responses=_ERRORS,
        openapi_extra=_body(service.SIMULATE_FIELDS, "SimulateRequest"),
    )
    async def post_simulate(request: Request) -> JSONResponse:
        """The closed-loop step response and its metrics: what `headingctl simulate --json`
        prints for the same options, plus each run's decimated `signals` (SI) and the
        `warnings` the command line would print."""
        s, given = await checked(request, service.SIMULATE_FIELDS)
        doc, caught = await compute(lambda: service.simulate_doc(s, given, caps))
        return JSONResponse({**doc, "warnings": caught})

    @app.post(
        "/simulate.csv",
        summary="The run as CSV (simulate --csv)",
        responses=_ERRORS,
        openapi_extra=_body(service.SIMULATE_FIELDS, "SimulateRequest"),
        response_class=Response,
    )
    async def post_simulate_csv(request: Request) -> Response:
        """Every signal of the run at full resolution, as `headingctl simulate --csv` writes
        it (the same columns, SI units in the names). One run: not with `compare`."""
        s, given = await checked(request, service.SIMULATE_FIELDS)
        if given.get("compare"):
            raise ApiError(
                [
                    item(
                        "compare",
                        True,
                        "false",
                        msg="compare: the CSV holds one run; give plant and actuator instead",
                    )
                ]
            )
        (results, _m, _i), _ = await compute(lambda: service.simulate_runs(s, given, caps))
        r = results[0]
        name = f"run-{r.scenario.plant}-{r.scenario.actuator}-{r.scenario.speed:g}mps.csv"
        return StreamingResponse(
            service.csv_text(r),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="{name}"'},
        )

    @app.post(
        "/bound",
        summary="The time-optimal bound",
        responses=_ERRORS,
        openapi_extra=_body(service.BOUND_FIELDS, "BoundRequest"),
    )
    async def post_bound(request: Request) -> JSONResponse:
        """The shortest settling time any controller could reach (the steering-rate and
        angle limits of the actuator, a 2 % band, the run as horizon, at most 10 s), which
        limits bind, and the extremal trajectory (decimated as `/simulate`'s signals)."""
        s, given = await checked(request, service.BOUND_FIELDS)
        doc, caught = await compute(lambda: service.bound_doc(s, given, caps))
        return JSONResponse({**doc, "warnings": caught})

    @app.post(
        "/inner-loop",
        summary="The inner loop's gain and figures",
        responses=_ERRORS,
        openapi_extra=_body(service.INNER_FIELDS, "InnerLoopRequest"),
    )
    async def post_inner(request: Request) -> JSONResponse:
        """Ka from a value, a damping or a bandwidth target (at most one; default critical
        damping), with the inner loop's stable range, margins, bandwidth and damping."""
        s, given = await checked(request, service.INNER_FIELDS)
        doc, caught = await compute(lambda: service.inner_doc_for(s, given))
        return JSONResponse({**doc, "warnings": caught})

    @app.post(
        "/gains.toml",
        summary="The gains as a schedule entry (TOML)",
        responses=_ERRORS,
        openapi_extra=_body(service.GAINS_FIELDS, "GainsRequest"),
        response_class=Response,
    )
    async def post_gains(request: Request) -> Response:
        """A one-point gain schedule (`headingctl schedule`'s format) holding the gains,
        verified as `design` verifies a design; `simulate --schedule FILE` reads it."""
        s, given = await checked(request, service.GAINS_FIELDS)
        (text, speed), _ = await compute(lambda: service.gains_toml(s, given))
        return Response(
            text,
            media_type="application/toml",
            headers={"Content-Disposition": f'attachment; filename="gains-{speed:g}mps.toml"'},
        )

    # -- design -----------------------------------------------------------------------

    @app.post(
        "/design",
        summary="Design to a spec (design --json)",
        responses={**_ERRORS, 503: {"description": "The design was stopped"}},
        openapi_extra=_body(service.DESIGN_FIELDS, "DesignRequest"),
    )
    async def post_design(request: Request) -> JSONResponse:
        """What `headingctl design --json` prints for the same options. Runs in the design
        worker process; cancelled (the process killed) when the client goes away."""
        s, given = await checked(request, service.DESIGN_FIELDS)
        job, caught = await compute(lambda: service.design_job(s, given))
        async with designs.slot():
            if await request.is_disconnected():
                worker.cancelled += 1
                return JSONResponse({"detail": "cancelled"}, status_code=499)
            try:
                kind, payload, more = await worker.run(
                    job, gone=request.is_disconnected, timeout=caps.design_seconds
                )
            except DesignCancelledError:
                return JSONResponse({"detail": "cancelled"}, status_code=499)
            except DesignTimeoutError:
                raise ApiError(
                    [
                        item(
                            "body",
                            None,
                            "a design that ends in time",
                            kind="timeout",
                            msg=f"the design ran longer than {caps.design_seconds:g} "
                            "s and was stopped",
                        )
                    ],
                    status=503,
                ) from None
            except WorkerDiedError as e:
                raise ApiError(
                    [
                        item(
                            "body",
                            None,
                            "a design",
                            kind="worker",
                            msg=f"the design worker ended unexpectedly (exit code "
                            f"{e.args[0]}); the next design starts a new one",
                        )
                    ],
                    status=503,
                ) from None
        warnings = list(dict.fromkeys([*caught, *more]))
        if kind == "error":
            raise ApiError(payload)
        if kind == "bug":
            text = (
                f"internal error, a bug in headingctl {__version__} ({payload}); please "
                "report it with the request body"
            )
            detail = [item("body", None, "", kind="bug", msg=text)]
            return JSONResponse({"detail": detail}, status_code=500)
        return JSONResponse({**payload, "warnings": warnings})

    # -- the server's bounds ----------------------------------------------------------

    @app.get("/limits", summary="The caps and what runs now")
    async def get_limits() -> JSONResponse:
        """The caps per request and at once (see above), the requests running and waiting
        now, the designs cancelled, and the design worker's process id."""
        return JSONResponse(
            {
                "caps": {f.name: getattr(caps, f.name) for f in dataclasses.fields(caps)},
                "simulate": quick.status(),
                "design": designs.status(),
                "designs_cancelled": worker.cancelled,
                "designs_timed_out": worker.timed_out,
                "design_workers_started": worker.started,
                "design_worker_pid": worker.pid,
                "last_design_pid": worker.last_pid,
                "friction_supported": service.FRICTION_SUPPORTED,
                "version": __version__,
            }
        )

    return app
