"""The explorer's web app (FastAPI): a static page and a small JSON API over one policy.

Routes:

- ``GET /``: the page (``static/index.html``; plain HTML + JavaScript, no build step);
- ``GET /api/info``: the environment (grid, walls, regions, horizon, objectives) and the run;
- ``GET /api/front``: the run's Pareto front (preferences and mean objective rewards);
- ``POST /api/episode/{scenario}``: one traced episode, ``scenario`` one of ``fixed``
  (``{"preference", "seed"}``), ``time-shift`` (``{"sequence", "period", "seed"}``) or
  ``region-shift`` (``{"lookahead", "rollouts", "start", "seed"}``).

Every request is validated: a bad preference or field is a 422 whose ``detail`` says what is
wrong, an unknown scenario a 404, a body over ``MAX_BODY_BYTES`` a 413 (counted while the body
is read, chunked or not, so an oversized body is never held whole), and a body that is not
JSON, nests deeper than ``MAX_BODY_DEPTH`` or holds an integer of more than
``MAX_INTEGER_DIGITS`` digits a 400: no request is a 500.
"""

from __future__ import annotations

import csv
import threading
from pathlib import Path

import jax
import numpy as np
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.concurrency import run_in_threadpool

from gpbppo.bounded_io import FileFormatError, parse_json
from gpbppo.envs.registry import spec_of
from gpbppo.evaluation.rollout import evaluate
from gpbppo.evaluation.scenarios import LOOKAHEADS, region_preferences
from gpbppo.explorer import episodes
from gpbppo.policy import Policy
from gpbppo.preferences import SELECTED_PREFERENCES, simplex_grid, validate_preference
from gpbppo.reference import ceiling
from gpbppo.results_io import read_csv

STATIC = Path(__file__).parent / "static"
MAX_BODY_BYTES = 16_384
MAX_BODY_DEPTH = 8  # a time-shift sequence is the deepest body: {"sequence": [[...]]}
MAX_INTEGER_DIGITS = 12  # a seed is at most 10 digits (MAX_SEED)
MAX_SEED = 2**31 - 1
MAX_FRONT_BYTES = 64 << 20  # a front.csv of the 3-objective 0.01 grid is about 1 MB


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid")
    seed: int = Field(0, ge=0, le=MAX_SEED)


class FixedRequest(_Request):
    preference: list[float] = Field(min_length=1, max_length=16)


class TimeShiftRequest(_Request):
    sequence: list[list[float]] = Field(min_length=1, max_length=10)
    period: int = Field(ge=1, le=1000)


class RegionShiftRequest(_Request):
    lookahead: int = Field(1, ge=1, le=20)
    rollouts: int = Field(5, ge=1, le=10)
    start: list[float] | None = Field(None, max_length=16)


SCENARIOS = {
    "fixed": FixedRequest,
    "time-shift": TimeShiftRequest,
    "region-shift": RegionShiftRequest,
}


def _message(err: ValidationError | RequestValidationError) -> str:
    parts = []
    for e in err.errors():
        where = ".".join(str(v) for v in e.get("loc", ()) if v != "body")
        parts.append(f"{where}: {e['msg']}" if where else e["msg"])
    return "; ".join(parts)


class FrontFileError(FileFormatError):
    """A ``--front`` file that is not a front of this run (unreadable, malformed, another K)."""


def load_front(path: Path, num_objectives: int) -> dict:
    """Preferences and objectives of a ``front.csv`` written by ``gpbppo eval front``, checked
    to be a front of a ``num_objectives``-objective run: ``preference_i`` and ``objective_i``
    columns for ``i < num_objectives``, finite numbers, preferences on the simplex;
    ``FrontFileError`` naming the file and the problem otherwise."""
    path = Path(path)
    where = f"--front {path}"
    try:
        if path.stat().st_size > MAX_FRONT_BYTES:
            raise FrontFileError(f"{where} is over the {MAX_FRONT_BYTES >> 20} MiB limit")
        rows = read_csv(path)
    except FileNotFoundError:
        raise FrontFileError(f"{where} does not exist") from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise FrontFileError(f"{where} cannot be read as CSV ({err})") from err
    if not rows:
        raise FrontFileError(f"{where} has no rows (expected `gpbppo eval front`'s front.csv)")
    names = [
        f"{prefix}_{i}" for prefix in ("preference", "objective") for i in range(num_objectives)
    ]
    missing = [name for name in names if name not in rows[0]]
    if missing:
        raise FrontFileError(
            f"{where} lacks the column(s) {', '.join(missing)} of a {num_objectives}-objective "
            "front (expected `gpbppo eval front`'s front.csv of this run)"
        )
    more = f"preference_{num_objectives}"
    if more in rows[0] or f"objective_{num_objectives}" in rows[0]:
        found = sum(
            1 for name in rows[0] if isinstance(name, str) and name.startswith("preference_")
        )
        raise FrontFileError(
            f"{where} is a front of {found} objectives; this run has {num_objectives}"
        )

    def number(row: dict, name: str, index: int) -> float:
        value = row.get(name)  # read_csv parsed numbers to floats; anything else is not one
        if not isinstance(value, float) or not np.isfinite(value):
            raise FrontFileError(
                f"{where}: row {index + 1}'s {name} is {value!r}, not a finite number"
            )
        return value

    preferences, objectives = (
        np.array(
            [
                [number(row, f"{prefix}_{k}", i) for k in range(num_objectives)]
                for i, row in enumerate(rows)
            ]
        )
        for prefix in ("preference", "objective")
    )
    for i, row in enumerate(preferences):
        try:
            validate_preference(row, num_objectives, name=f"row {i + 1}'s preference")
        except ValueError as err:
            raise FrontFileError(f"{where}: {err}") from None
    return {"preferences": preferences.tolist(), "objectives": objectives.tolist()}


def measure_front(policy: Policy, episodes_per_point: int = 20, seed: int = 0) -> dict:
    """A quick front when the run has no front results: the 0.01 grid (two objectives) or
    the 0.05 grid (three), ``episodes_per_point`` episodes each."""
    step = 0.01 if policy.num_objectives == 2 else 0.05
    grid = simplex_grid(policy.num_objectives, step)
    results = evaluate(policy, grid, episodes_per_point, jax.random.PRNGKey(seed))
    return {
        "preferences": np.round(grid.astype(np.float64), 6).tolist(),
        "objectives": results.objective_rewards.mean(1).tolist(),
    }


def create_app(policy: Policy, run: str, front_file: str | Path | None = None) -> FastAPI:
    """The app for ``policy``; the front comes from ``front_file`` or is measured once."""
    if front_file is not None:
        front = load_front(Path(front_file), policy.num_objectives)
        front["source"] = f"front results {front_file}"
    else:
        front = measure_front(policy)
        front["source"] = (
            "measured at start-up (20 episodes per preference; run `gpbppo eval front` for the full front)"
        )
    lock = threading.Lock()  # one computation at a time: the two cores are shared
    env = policy.env
    params = policy.env_params
    info = {
        "run": run,
        "env_id": policy.env_id,
        "description": spec_of(policy.env_id).description,
        "num_objectives": env.num_objectives,
        "height": env.height,
        "width": env.width,
        "horizon": int(params.max_steps),
        "walls": np.asarray(params.walls).astype(int).tolist(),
        "region_map": np.asarray(params.region_map).tolist(),
        "region_preferences": region_preferences(policy.env_id).tolist(),
        "selected_preferences": [list(p) for p in SELECTED_PREFERENCES[env.num_objectives]],
        "lookaheads": list(LOOKAHEADS),
        "ceilings": {
            ",".join(f"{v:g}" for v in p): ceiling(policy.env_id, p)
            for p in SELECTED_PREFERENCES[env.num_objectives]
        },
        "trained_steps": policy.meta.get("step"),
    }

    app = FastAPI(title="gpbppo explorer", docs_url="/api/docs", redoc_url=None)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, err: RequestValidationError):
        return JSONResponse({"detail": _message(err)}, status_code=422)

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html")

    @app.get("/api/info")
    def get_info():
        return info

    @app.get("/api/front")
    def get_front():
        return front

    @app.post("/api/episode/{scenario}")
    async def episode(scenario: str, request: Request):
        if scenario not in SCENARIOS:
            return JSONResponse(
                {"detail": f"unknown scenario {scenario!r}; one of {', '.join(SCENARIOS)}"},
                status_code=404,
            )
        declared = request.headers.get("content-length", "")
        if declared.isdigit() and len(declared) < 20 and int(declared) > MAX_BODY_BYTES:
            return _too_large(f"{int(declared)} bytes")
        body = bytearray()
        async for chunk in request.stream():  # counted as it arrives, chunked bodies too
            body += chunk
            if len(body) > MAX_BODY_BYTES:
                return _too_large(f"more than {MAX_BODY_BYTES} bytes")
        try:
            data = parse_json(
                bytes(body) or b"{}",
                "body",
                max_depth=MAX_BODY_DEPTH,
                max_digits=MAX_INTEGER_DIGITS,
            )
        except FileFormatError as err:  # not JSON, too deep, a huge integer
            return JSONResponse({"detail": str(err)}, status_code=400)
        try:
            req = SCENARIOS[scenario].model_validate(data)
        except ValidationError as err:
            return JSONResponse({"detail": _message(err)}, status_code=422)

        def compute():
            with lock:
                return _run(policy, scenario, req)

        try:  # off the event loop: the page's other requests are served meanwhile
            return await run_in_threadpool(compute)
        except ValueError as err:  # a preference off the simplex, a bad length
            return JSONResponse({"detail": str(err)}, status_code=422)

    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return app


def _too_large(size: str) -> JSONResponse:
    return JSONResponse(
        {"detail": f"request body of {size} is over the {MAX_BODY_BYTES}-byte limit"},
        status_code=413,
    )


def _run(policy: Policy, scenario: str, req) -> dict:
    horizon, k = int(policy.env_params.max_steps), policy.num_objectives
    if scenario == "fixed":
        w = validate_preference(req.preference, k)
        return episodes.fixed_episode(policy, w, req.seed)
    if scenario == "time-shift":
        if req.period > horizon:
            raise ValueError(f"period must be at most the horizon {horizon}, got {req.period}")
        sequence = [validate_preference(w, k, f"sequence[{i}]") for i, w in enumerate(req.sequence)]
        return episodes.time_shift_episode(policy, sequence, req.period, req.seed)
    start = None if req.start is None else validate_preference(req.start, k, "start")
    return episodes.region_shift_episode(policy, req.lookahead, req.rollouts, req.seed, start)
