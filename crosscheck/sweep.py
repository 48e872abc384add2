"""Parameter sweeps: stability, resonance and model-form error over a grid, run on Dask.

A sweep varies one or two numeric keys of the parameter file (``--param
operation.crank_speed_rpm=50:800:5``); every grid point is one task that runs the
single-speed study (:func:`point_metrics`) and writes its own result file atomically
(``DIR/points/<id>.json``), so a stopped sweep resumes where it left off. A worker process
builds the model once per model-defining configuration (:func:`model_of`) and runs every
point of it on that model with the point's own propagation settings (a speed sweep: one
model per worker). A point that fails
(unstable, non-finite, solver failure) is recorded with its error; the sweep goes on.

Per point:

* ``native`` — per case (``uncontrolled``, ``controlled``) of
  :func:`native_model.study.run_study`: the largest Floquet multiplier, the steady peak and
  RMS of the coupler midpoint, and when controlled the largest actuator voltage and the
  saturated fraction;
* ``frozen_hz`` — the frozen natural frequencies over the cycle's range of crank angles
  (min, mean, max per mode), for the Campbell diagram;
* ``exudyn`` / ``nrmse`` — the Exudyn steady cycle of the uncontrolled linkage and the
  native-vs-Exudyn NRMSE of each native variant (:data:`NATIVE_VARIANTS`), both with
  stiffness-proportional damping as in the cross-check
  (:func:`crosscheck.scenarios.uncontrolled_response`).

What a sweep finds (:func:`findings`): Campbell crossings of the frozen frequencies with the
crank harmonics ``k * Omega``, the ranges where a Floquet multiplier leaves the unit
circle, and the parameter up to which each native variant stays within 1 % and 5 % of Exudyn.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from crosscheck.outputs import probe_folder, take_lock, to_jsonable, write_atomic
from native_model.errors import InputError, NumericalError
from native_model.parameters import Config, config_from_dict, model_defining

#: The key of the crank speed; a sweep over it draws harmonics that move with the parameter.
SPEED_KEY = "operation.crank_speed_rpm"
#: Crank angles per cycle at which the frozen frequencies are taken (their range over a cycle).
FROZEN_ANGLES = 36
#: A transient has decayed when it is below this fraction of its start (Exudyn cycle count).
SETTLE = 1e-3
#: Model-form error levels whose reach the sweep reports (NRMSE, fraction).
TRUST_LEVELS = (0.01, 0.05)


# --- the grid -----------------------------------------------------------------------------
def _split_key(key: str) -> list:
    return [int(p) if p.isdigit() else p for p in key.split(".")]


def _lookup(data, key: str):
    node = data
    for part in _split_key(key):
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            raise InputError(f"{key} is not a key of the parameter file", "param") from None
    return node


def parse_param(text: str, cfg: Config) -> tuple[str, list]:
    """Parse ``KEY=a:b:step`` (inclusive range) or ``KEY=v1,v2,...`` into (key, values).

    The key must name a numeric value of the parameter file (dotted path, list items by
    index: ``patches.2.center_mm``); integer keys take integer values only.

    Raises
    ------
    InputError
        On a malformed range, a key that is not numeric, or values of the wrong kind.
    """
    key, sep, spec = text.partition("=")
    key = key.strip()
    if not sep or not key or not spec.strip():
        raise InputError(f"expected KEY=a:b:step or KEY=v1,v2,..., got {text!r}", "param")
    current = _lookup(cfg.model_dump(), key)
    if isinstance(current, bool) or not isinstance(current, (int, float)):
        raise InputError(f"{key} is not a numeric key (it holds {current!r})", "param")
    try:
        numbers = [float(x) for x in spec.split(":" if ":" in spec else ",")]
    except ValueError:
        raise InputError(f"{key}: not numbers: {spec!r}", "param") from None
    if ":" in spec:
        if len(numbers) != 3 or not numbers[2] > 0 or numbers[1] < numbers[0]:
            raise InputError(f"{key}: a range a:b:step needs b >= a and step > 0, got {spec!r}", "param")
        a, b, step = numbers
        values = [round(a + i * step, 12) for i in range(int(math.floor((b - a) / step + 1e-9)) + 1)]
    else:
        values = numbers
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{key}: values must be finite", "param")
    if isinstance(current, int):
        if any(v != round(v) for v in values):
            raise InputError(f"{key}: is an integer key, got {spec!r}", "param")
        values = [int(round(v)) for v in values]
    if len(set(values)) != len(values):
        raise InputError(f"{key}: repeated values in {spec!r}", "param")
    return key, values


def with_point(cfg: Config, point: dict) -> Config:
    """The configuration with the point's keys replaced (re-validated like a loaded file)."""
    data = cfg.model_dump()
    for key, value in point.items():
        *head, last = _split_key(key)
        node = data
        for part in head:
            node = node[part]
        node[last] = value
    return config_from_dict(data)


def grid(params: list[tuple[str, list]]) -> list[dict]:
    """All points of one or two parameters (the first varies fastest)."""
    if not 1 <= len(params) <= 2:
        raise InputError(f"give one or two parameters, got {len(params)}", "param")
    if len(params) == 2 and params[0][0] == params[1][0]:
        raise InputError(f"{params[0][0]} given twice", "param")
    (k1, v1), *rest = params
    if not rest:
        return [{k1: a} for a in v1]
    k2, v2 = rest[0]
    return [{k1: a, k2: b} for b in v2 for a in v1]


def point_id(point: dict) -> str:
    """A stable file name for a point: a hash of its keys and values."""
    return hashlib.sha1(json.dumps(point, sort_keys=True).encode()).hexdigest()[:16]


# --- the per-point computation ------------------------------------------------------------
@dataclass(frozen=True)
class SweepSpec:
    """What every point computes (fixed for a sweep; part of what --resume checks)."""

    solver: str = "native"              # native | exudyn | both
    control: str = "both"               # off | on | both
    cycles: int | None = None           # native cycles (None: from the config)
    subintervals: int | None = None     # native subintervals (None: from the config)
    modes: int = 3                      # frozen modes in the Campbell diagram
    harmonics: int = 8                  # crank harmonics k = 1..harmonics
    exudyn_mesh: int = 2                # elements per link of both models in the comparison
    exudyn_subintervals: int = 720      # native subintervals of the comparison
    exudyn_steps_per_cycle: int = 2000
    exudyn_cycles: int | None = None    # None: enough for the slowest mode to settle
    step_check: bool = True             # the uncontrolled Floquet multiplier at half the step too
    scheme: str = "radau"               # native time scheme (radau or paper)

    def __post_init__(self):
        if self.solver not in ("native", "exudyn", "both"):
            raise InputError(f"expected native, exudyn or both, got {self.solver!r}", "solver")
        if self.control not in ("off", "on", "both"):
            raise InputError(f"expected off, on or both, got {self.control!r}", "control")
        for name in ("modes", "harmonics", "exudyn_mesh", "exudyn_subintervals", "exudyn_steps_per_cycle"):
            if getattr(self, name) < 1:
                raise InputError(f"expected a positive integer, got {getattr(self, name)}", name)

    def as_dict(self) -> dict:
        """The settings as a plain dict (field name -> value)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _case_metrics(m: dict) -> dict:
    keep = ("floquet_max_abs", "steps_per_cycle", "time_error_estimate", "steady_peak_m", "steady_rms_m",
            "steady_source", "max_abs_voltage_V", "saturated_fraction")
    return {k: m[k] for k in keep if k in m}


#: Models one process keeps (the most recently used): one per model-defining configuration
#: of the points it ran (a two-parameter sweep over a model key and the speed needs one per
#: value of the model key; a speed sweep one).
MODELS_KEPT = 4
_models: OrderedDict = OrderedDict()


def model_of(cfg: Config):
    """The paper-mesh model of `cfg`, built once per model-defining configuration in this
    process (:func:`native_model.parameters.model_defining`: points that differ in their
    propagation settings only, e.g. the crank speed, share it; it is refused by
    :func:`native_model.study.run_study` for any other)."""
    from native_model.assembly import build_model

    key = json.dumps(model_defining(cfg), sort_keys=True)
    if key in _models:
        _models.move_to_end(key)
    else:
        _models[key] = build_model(cfg)
        while len(_models) > MODELS_KEPT:
            _models.popitem(last=False)
    return _models[key]


def native_point(cfg: Config, spec: SweepSpec) -> dict:
    """The native quantities of one point: the single-speed study of each case."""
    from native_model.study import run_study

    st = run_study(cfg, spec.control, spec.cycles, spec.subintervals, scheme=spec.scheme, model=model_of(cfg))
    return {name: _case_metrics(c.metrics) for name, c in st.cases.items()}


#: A point's Floquet multiplier counts as converged in the time step when doubling the step
#: changes the uncontrolled |mu| by at most this much (absolute: stability is decided by the
#: distance of |mu| to 1, and the chart draws |mu| against that line). Measured on the
#: paper's linkage: with the Radau default the study's steps n against n/2 change |mu| by at
#: most 0.0013 (50 rpm, |mu| 0.0009 -> 0.0022; 100 rpm 0.0009, 300 rpm 0.0004, 500 rpm 3e-5,
#: 800 rpm 1e-4), while the paper scheme at S = 360 puts a spurious unstable range at
#: 630-780 rpm (|mu| = 2.02 at 700 rpm, 0.62 at S = 720 and 1440).
STEP_TOLERANCE = 0.01


def step_check(cfg: Config, spec: SweepSpec, case: dict | None = None) -> dict:
    """A step-doubling estimate of the uncontrolled Floquet multiplier's time-discretisation
    error: ``|mu|`` at two step sizes and their difference.

    With the study's uncontrolled `case` (its ``floquet_max_abs`` at ``steps_per_cycle`` n)
    the other size is n/2 (cheap; the change bounds the error of the finer n). Without (the
    study failed, e.g. unstable) ``|mu|`` is taken at the sweep's subintervals S and at 2 S:
    whether a finer step keeps the instability.
    """
    def at(n):
        return floquet_max_abs(cfg, replace(spec, control="off", subintervals=n))["uncontrolled"]

    if case is not None:
        n, mu = case["steps_per_cycle"], case["floquet_max_abs"]
        other = n // 2
    else:
        n = cfg.simulation.subintervals if spec.subintervals is None else spec.subintervals
        mu, other = at(n), 2 * n
    mu2 = at(other)
    change = abs(mu2 - mu)
    return {"steps_per_cycle": [n, other], "floquet_max_abs": [mu, mu2], "change": change,
            "converged": bool(change <= STEP_TOLERANCE)}


def floquet_max_abs(cfg: Config, spec: SweepSpec) -> dict:
    """Largest Floquet multiplier of each case, also where the loop is unstable (a failed
    study still has a place on the stability chart)."""
    from native_model.simulation import Propagation, precompute

    S = cfg.simulation.subintervals if spec.subintervals is None else spec.subintervals
    prop = precompute(model_of(cfg), Propagation.of(cfg, S, control=spec.control != "off", scheme=spec.scheme))
    out = {}
    for name in cases(spec.control):
        on = name == "controlled"
        Phi, _ = (prop if on else prop.open_loop).monodromy()
        out[name] = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    return out


def cases(control: str) -> list[str]:
    """The study's cases for ``--control off|on|both``."""
    return [n for n, on in (("uncontrolled", control != "on"), ("controlled", control != "off")) if on]


def frozen_range(cfg: Config, count: int) -> dict:
    """Frozen frequencies (Hz) of the first `count` modes over one cycle: min, mean, max."""
    from native_model.modes import frozen_modes

    ang = np.arange(FROZEN_ANGLES) * 2 * np.pi / FROZEN_ANGLES
    F = np.array([f.frequencies_hz for f in frozen_modes(model_of(cfg), ang, count)])
    return {"min": F.min(0).tolist(), "mean": F.mean(0).tolist(), "max": F.max(0).tolist()}


def exudyn_cycles_needed(cfg: Config, f_min_hz: float) -> int:
    """Cycles after which the slowest mode's transient (ratio ``cfg.model.damping_ratio``)
    has decayed to :data:`SETTLE` of its start, at least 3."""
    decay_per_cycle = 2 * np.pi * cfg.model.damping_ratio * f_min_hz * cfg.operation.period
    return max(3, int(math.ceil(math.log(1 / SETTLE) / decay_per_cycle)))


def exudyn_point(cfg: Config, spec: SweepSpec, f_min_hz: float) -> tuple[dict, dict]:
    """Exudyn's uncontrolled steady cycle (one run) and the NRMSE of each native variant of
    the cross-check (:data:`crosscheck.scenarios.VARIANTS`: geometric stiffness ``none`` =
    plain KED, ``quasi_static``, ``dynamic`` = matched) against it."""
    from crosscheck.scenarios import QUICK, VARIANTS, uncontrolled_response
    from native_model.cycle_metrics import peak_rms

    cycles = spec.exudyn_cycles or exudyn_cycles_needed(cfg, f_min_hz)
    st = replace(QUICK, response_mesh=spec.exudyn_mesh, subintervals=spec.exudyn_subintervals,
                 exudyn_cycles=cycles, steps_per_cycle=spec.exudyn_steps_per_cycle, refine=())
    r = uncontrolled_response(cfg, st, progress=lambda s: None, variants=VARIANTS)
    nrmse = {v: {**c["nrmse"], "max": max(c["nrmse"].values()), "native_peak_m": c["native_peak_m"]}
             for v, c in r["native"].items()}
    exu = {"uncontrolled": {**peak_rms(r["exudyn_mid"]).as_dict(), "cycles": cycles, "damping_model": "stiffness"}}
    return exu, nrmse


def point_metrics(cfg: Config, spec: SweepSpec, rec: dict) -> None:
    """Everything one sweep point computes, from its configuration (see the module doc),
    added to the record `rec` as it goes (what was computed before a failure stays)."""
    rec["frozen_hz"] = frozen_range(cfg, spec.modes)
    if spec.solver in ("native", "both"):
        try:
            rec["native"] = native_point(cfg, spec)
        finally:  # also for a study that failed (an unstable loop may be the step's artefact)
            if spec.step_check:
                rec["step_check"] = step_check(cfg, spec, rec.get("native", {}).get("uncontrolled"))
    if spec.solver in ("exudyn", "both"):
        rec["exudyn"], rec["nrmse"] = exudyn_point(cfg, spec, rec["frozen_hz"]["min"][0])


def run_point(cfg_data: dict, point: dict, spec: SweepSpec, out_dir: str | None = None,
              compute=point_metrics) -> dict:
    """One task: compute a point, record a failure with its error, write the result file.

    `cfg_data` is the base configuration as a plain mapping (it travels to Dask workers);
    ``compute(cfg, spec, rec)`` fills the record; the file ``out_dir/points/<id>.json`` is
    written atomically (when `out_dir` is given). A point whose study fails numerically (an
    unstable loop) still records its Floquet multipliers (``native_floquet_max_abs``). Bad
    input (an :class:`InputError` of a setting, such as too few subintervals) is returned
    as status ``bad_input`` with no file: :func:`execute` stops the sweep on it.
    """
    t0 = time.perf_counter()
    rec = {"point": point, "id": point_id(point), "status": "ok", "error": None, "pid": os.getpid()}
    try:
        cfg = with_point(config_from_dict(cfg_data), point)
        compute(cfg, spec, rec)
    except InputError as exc:  # a setting every point shares is bad: the sweep stops (no file)
        return {**to_jsonable(rec), "status": "bad_input", "error": exc.reason, "parameter": exc.parameter}
    except Exception as exc:  # noqa: BLE001 - a failed point is recorded with its error; the sweep goes on
        rec["status"] = "failed"
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = traceback.format_exc(limit=4)
        if isinstance(exc, NumericalError) and compute is point_metrics and spec.solver != "exudyn" \
                and "native" not in rec:
            try:
                rec["native_floquet_max_abs"] = floquet_max_abs(cfg, spec)
            except Exception as inner:  # noqa: BLE001 - recorded like the point's own error
                rec["native_floquet_max_abs_error"] = f"{type(inner).__name__}: {inner}"
    rec["wall_time_s"] = time.perf_counter() - t0
    rec = to_jsonable(rec)
    if out_dir is not None:
        write_atomic(_points_dir(Path(out_dir)) / f"{rec['id']}.json", json.dumps(rec, indent=1) + "\n")
    return rec


# --- execution ----------------------------------------------------------------------------
def _points_dir(out: Path) -> Path:
    d = out / "points"
    d.mkdir(parents=True, exist_ok=True)
    return d


def load_done(out: Path, points: list[dict]) -> dict:
    """Result files already written for these points (by id); unreadable ones, and points
    whose task itself failed (a worker lost), are redone."""
    done = {}
    for p in points:
        f = out / "points" / f"{point_id(p)}.json"
        try:
            rec = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if rec.get("point") == to_jsonable(p) and not rec.get("task_failure"):
            done[rec["id"]] = rec
    return done


#: Modules a local cluster's worker processes import before they start (see :func:`_local_client`).
WORKER_PRELOAD = ("distributed", "numpy", "scipy.linalg", "native_model.study", "native_model.modes",
                  "crosscheck.sweep")


def _local_client(workers: int):
    """A client of a new local cluster of `workers` single-threaded worker processes.

    Where the platform has it, the workers are forked from one fork server that has imported
    :data:`WORKER_PRELOAD` (instead of each spawned worker importing them itself): measured
    under a load average of 19, the start of 2 workers and their first tasks took 4.8 s + 0.5 s
    instead of 15.8 s + 14.4 s, and 0 s instead of 4.4 s of the workers' CPU. One BLAS thread
    per worker (Dask sets ``OPENBLAS_NUM_THREADS=1`` etc. before the fork server starts).
    """
    import logging
    import multiprocessing

    import dask
    from distributed import Client, LocalCluster

    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    with dask.config.set({"distributed.worker.multiprocessing-method": method}):
        if method == "forkserver":
            from distributed.utils import get_mp_context

            get_mp_context().set_forkserver_preload(list(WORKER_PRELOAD))  # after Dask's own list
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster), cluster


def execute(cfg: Config, points: list[dict], spec: SweepSpec, out: Path, done: dict,
            scheduler: str | None = None, workers: int | None = None, serial: bool = False,
            progress=None, compute=point_metrics) -> dict:
    """Run the points not in `done`; return all records by id.

    ``serial`` runs them one after another in this process; otherwise on Dask: the cluster
    at `scheduler`, or a local cluster of `workers` processes (default: this machine's cores).
    Records a task returns are written here too if the worker could not (no shared folder).
    """
    todo = [p for p in points if point_id(p) not in done]
    records = dict(done)
    cfg_data = cfg.model_dump()
    bar = progress(len(points)) if progress else None
    if bar is not None:
        bar.update(len(done))

    def finish(rec):
        if rec["status"] == "bad_input":  # the library's parameter name; the command line shows its flag
            where = "" if rec["parameter"] else f"at {rec['point']}: "
            raise InputError(where + rec["error"], rec["parameter"])
        records[rec["id"]] = rec
        f = _points_dir(out) / f"{rec['id']}.json"
        if not f.exists():
            write_atomic(f, json.dumps(rec, indent=1) + "\n")
        if rec["status"] != "ok":
            print(f"point {rec['point']} failed: {rec['error']}", file=sys.stderr)
        if bar is not None:
            bar.update(1)

    if not todo:
        pass
    elif serial:
        for p in todo:
            finish(run_point(cfg_data, p, spec, str(out), compute))
    else:
        from distributed import Client, as_completed

        if scheduler:
            try:
                client, cluster = Client(scheduler, timeout="10s"), None
            except (OSError, TimeoutError) as exc:
                raise InputError(f"cannot reach a Dask scheduler at {scheduler}: {exc}", "scheduler") from None
        else:
            client, cluster = _local_client(workers or os.cpu_count() or 1)
        try:
            futures = {client.submit(run_point, cfg_data, p, spec, str(out.resolve()), compute,
                                     key=f"sweep-point-{point_id(p)}-{os.getpid()}", pure=False): p for p in todo}
            for fut in as_completed(futures):
                try:
                    rec = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. the worker died: recorded, redone on --resume
                    p = futures[fut]
                    # the worker may have written the point's file before it died (its result lost)
                    rec = load_done(out, [p]).get(point_id(p)) or to_jsonable(
                        {"point": p, "id": point_id(p), "status": "failed", "task_failure": True,
                         "error": f"the task failed: {type(exc).__name__}: {exc}"})
                finish(rec)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    if bar is not None:
        bar.close()
    return records


# --- what a sweep finds -------------------------------------------------------------------
def crank_rpm(cfg: Config, point: dict) -> float:
    """Crank speed (rpm) of a point: the swept value or the configuration's."""
    return float(point.get(SPEED_KEY, cfg.operation.crank_speed_rpm))


def campbell_crossings(x: np.ndarray, rpm: np.ndarray, freq: np.ndarray, harmonics: int) -> list[dict]:
    """Where a frozen frequency meets a crank harmonic ``k * rpm / 60`` along a sweep.

    `x` (n,) the swept parameter (ascending), `rpm` (n,) the crank speed at each point,
    `freq` (n, m) a frozen frequency per mode. Between neighbouring points both sides are
    linear in x; a sign change of ``freq - k rpm / 60`` is a crossing, found by linear
    interpolation (exact where both are linear, as for a sweep over the crank speed).
    """
    out = []
    for j in range(freq.shape[1]):
        for k in range(1, harmonics + 1):
            g = freq[:, j] - k * rpm / 60.0
            for i in range(len(x) - 1):
                if g[i] == 0 or g[i] * g[i + 1] < 0:
                    t = g[i] / (g[i] - g[i + 1])
                    out.append({"mode": j + 1, "harmonic": k, "x": float(x[i] + t * (x[i + 1] - x[i])),
                                "rpm": float(rpm[i] + t * (rpm[i + 1] - rpm[i])),
                                "frequency_hz": float(freq[i, j] + t * (freq[i + 1, j] - freq[i, j]))})
            if g[-1] == 0:
                out.append({"mode": j + 1, "harmonic": k, "x": float(x[-1]), "rpm": float(rpm[-1]),
                            "frequency_hz": float(freq[-1, j])})
    return sorted(out, key=lambda c: (c["x"], c["mode"]))


def unstable_ranges(x: np.ndarray, mu: np.ndarray) -> list[dict]:
    """Ranges of `x` where the largest Floquet multiplier `mu` is outside the unit circle.

    Each range's ends are where ``|mu| - 1`` changes sign, by linear interpolation between
    neighbouring points (a range open at the sweep's end keeps that end).
    """
    g = np.asarray(mu, float) - 1.0
    ok = np.isfinite(g)
    x, g = np.asarray(x, float)[ok], g[ok]

    def edge(i):  # where g crosses zero between points i and i + 1
        return float(x[i] + g[i] / (g[i] - g[i + 1]) * (x[i + 1] - x[i]))

    out, first = [], None
    for i in range(len(x)):
        if g[i] > 0 and first is None:
            first = i
        if first is not None and (i == len(x) - 1 or g[i + 1] <= 0):
            out.append({"from": float(x[0]) if first == 0 else edge(first - 1),
                        "to": float(x[-1]) if i == len(x) - 1 else edge(i),
                        "max_abs": float(g[first:i + 1].max() + 1.0)})
            first = None
    return out


def trusted_up_to(x: np.ndarray, err: np.ndarray, level: float) -> float | None:
    """The largest x up to which `err` stays within `level` from the sweep's start (linear
    interpolation to the first exceedance); None if the first point already exceeds it."""
    x, err = np.asarray(x, float), np.asarray(err, float)
    if not err[0] <= level:
        return None
    for i in range(1, len(x)):
        if not err[i] <= level:
            if not np.isfinite(err[i]):
                return float(x[i - 1])
            return float(x[i - 1] + (level - err[i - 1]) / (err[i] - err[i - 1]) * (x[i] - x[i - 1]))
    return float(x[-1])


def local_maxima(x: np.ndarray, y: np.ndarray) -> list[float]:
    """The x of interior local maxima of `y` (resonance peaks seen in a response)."""
    y = np.asarray(y, float)
    return [float(x[i]) for i in range(1, len(y) - 1) if y[i] > y[i - 1] and y[i] >= y[i + 1]]


def table(cfg: Config, params: list[tuple[str, list]], records: dict) -> dict:
    """The sweep's results as arrays over the grid's first parameter, one row per value of
    the second (a single row for a one-parameter sweep). Failed points hold NaN."""
    (k1, v1), *rest = params
    rows = rest[0][1] if rest else [None]
    out = {"x_key": k1, "x": list(v1), "row_key": rest[0][0] if rest else None, "rows": []}
    for r in rows:
        pts = [{k1: a, **({rest[0][0]: r} if rest else {})} for a in v1]
        recs = [records.get(point_id(p)) or {"status": "missing"} for p in pts]
        row = {"value": r, "rpm": [crank_rpm(cfg, p) for p in pts],
               "status": [rec["status"] for rec in recs], "error": [rec.get("error") for rec in recs]}

        def col(fn):
            vals = []
            for rec in recs:
                try:
                    v = fn(rec)
                except (KeyError, TypeError, IndexError):
                    v = None
                vals.append(np.nan if v is None else v)
            return np.array(vals, float)

        for case in ("uncontrolled", "controlled"):
            row[f"floquet_{case}"] = col(lambda rec, c=case: rec["native"][c]["floquet_max_abs"]
                                         if rec["status"] == "ok" else rec["native_floquet_max_abs"][c])
            for ax in "xy":
                row[f"peak_{case}_{ax}"] = col(lambda rec, c=case, a=ax: rec["native"][c]["steady_peak_m"][a])
                row[f"rms_{case}_{ax}"] = col(lambda rec, c=case, a=ax: rec["native"][c]["steady_rms_m"][a])
        row["step_change"] = col(lambda rec: rec["step_check"]["change"])
        row["max_voltage_V"] = col(lambda rec: max(rec["native"]["controlled"]["max_abs_voltage_V"].values()))
        row["saturated_fraction"] = col(lambda rec: rec["native"]["controlled"]["saturated_fraction"])
        for ax in "xy":
            row[f"peak_exudyn_{ax}"] = col(lambda rec, a=ax: rec["exudyn"]["uncontrolled"]["steady_peak_m"][a])
        variants = sorted({v for rec in recs for v in (rec.get("nrmse") or {})})
        row["nrmse"] = {v: col(lambda rec, v=v: rec["nrmse"][v]["max"]) for v in variants}
        n_modes = max((len(rec["frozen_hz"]["mean"]) for rec in recs if "frozen_hz" in rec), default=0)
        for stat in ("min", "mean", "max"):
            row[f"frozen_{stat}"] = np.array([[np.nan] * n_modes if "frozen_hz" not in rec else rec["frozen_hz"][stat]
                                              for rec in recs], float).reshape(len(recs), n_modes)
        out["rows"].append(row)
    return out


def findings(tab: dict, spec: SweepSpec) -> dict:
    """Crossings, unstable ranges, response peaks and model-form trust limits per row, and
    the points whose Floquet multiplier is not converged in the time step
    (``step_unconverged``: doubling the step changes it by more than :data:`STEP_TOLERANCE`)."""
    x = np.asarray(tab["x"], float)
    rows = []
    for row in tab["rows"]:
        rpm = np.asarray(row["rpm"], float)
        f = {"value": row["value"], "campbell_crossings": [], "unstable": {}, "peak_maxima": {},
             "trusted_up_to": {}}
        mean = row["frozen_mean"]
        if mean.size and np.all(np.isfinite(mean)):
            f["campbell_crossings"] = campbell_crossings(x, rpm, mean, spec.harmonics)
        for case in ("uncontrolled", "controlled"):
            mu = row[f"floquet_{case}"]
            if np.any(np.isfinite(mu)):
                f["unstable"][case] = unstable_ranges(x, mu)
            peak = np.hypot(row[f"peak_{case}_x"], row[f"peak_{case}_y"])
            if np.any(np.isfinite(peak)):
                f["peak_maxima"][case] = local_maxima(x, peak)
        change = row["step_change"]
        f["step_unconverged"] = [float(a) for a, c in zip(x, change) if c > STEP_TOLERANCE]
        for v, err in row["nrmse"].items():
            f["trusted_up_to"][v] = {f"{lvl:g}": trusted_up_to(x, err, lvl) for lvl in TRUST_LEVELS}
        rows.append(f)
    return {"rows": rows}


# --- a whole sweep ------------------------------------------------------------------------
def manifest(cfg: Config, params: list[tuple[str, list]], spec: SweepSpec) -> dict:
    """What defines a sweep; ``--resume`` continues only a sweep with the same manifest."""
    return to_jsonable({"params": [{"key": k, "values": v} for k, v in params], "spec": spec.as_dict(),
                        "config": cfg.model_dump()})


def _check_resumable(out: Path, man: dict) -> None:
    f = out / "manifest.json"
    try:
        old = json.loads(f.read_text())
    except OSError:
        return
    except ValueError:
        raise InputError(f"{f} is not valid JSON", "resume") from None
    diff = [k for k in man if old.get(k) != man[k]]
    if diff:
        raise InputError(f"{out} holds a different sweep ({', '.join(diff)} differ); "
                         "use the same arguments or another --out", "resume")


def run_sweep(cfg: Config, params: list[tuple[str, list]], spec: SweepSpec, out: Path,
              resume: bool = False, scheduler: str | None = None, workers: int | None = None,
              serial: bool = False, progress=None, compute=point_metrics) -> tuple[dict, list[Path]]:
    """Run a sweep into `out`: point files, ``sweep.json``, the figures and ``sweep.html``.

    Parameters
    ----------
    cfg : Config
        The base configuration; each point replaces the swept keys.
    params : list of (key, values)
        One or two parameters (:func:`parse_param`); two make a grid.
    spec : SweepSpec
        What each point computes.
    out : Path
        Output folder; ``out/points/<id>.json`` per point.
    resume : bool
        Keep the point files of an interrupted run of the same sweep (same manifest).
    scheduler, workers, serial
        Where the points run (:func:`execute`).
    progress : callable or None
        ``progress(total)`` returns a bar with ``update(n)`` and ``close()``.

    Returns
    -------
    summary : dict
        The content of ``sweep.json``.
    paths : list of Path
        The files written (besides the point files).
    """
    points = grid(params)
    for p in points:  # every point's configuration is valid before anything runs
        try:
            with_point(cfg, p)
        except InputError as exc:
            raise InputError(f"point {p}: {exc}", "param") from None
    out = Path(out)
    man = manifest(cfg, params, spec)
    probe_folder(out, "out")
    lock = take_lock(out)  # one sweep at a time in a folder (held to the end of this run)
    try:
        if resume:
            _check_resumable(out, man)
        else:  # a fresh sweep: no point files of an earlier one stay beside its own
            for f in _points_dir(out).glob("*.json"):
                f.unlink()
        write_atomic(out / "manifest.json", json.dumps(man, indent=1) + "\n")
        done = load_done(out, points) if resume else {}
        t0 = time.perf_counter()
        records = execute(cfg, points, spec, out, done, scheduler, workers, serial, progress, compute)
        wall = time.perf_counter() - t0
        return _summarise(cfg, params, spec, out, points, records, done, wall)
    finally:
        lock.close()


def _summarise(cfg, params, spec, out, points, records, done, wall) -> tuple[dict, list[Path]]:
    """Write ``sweep.json`` and the report of a finished sweep (:func:`run_sweep`)."""
    from crosscheck import sweep_report

    tab = table(cfg, params, records)
    found = findings(tab, spec)
    ok = sum(records[point_id(p)]["status"] == "ok" for p in points)
    summary = to_jsonable({
        "params": [k for k, _ in params], "spec": spec.as_dict(),
        "counts": {"points": len(points), "ok": ok, "failed": len(points) - ok, "resumed": len(done)},
        "wall_time_s": wall, "findings": found,
        "points": [records[point_id(p)] for p in points]})
    paths = [out / "sweep.json"]
    write_atomic(paths[0], json.dumps(summary, indent=1) + "\n")
    paths += sweep_report.write_report(summary, tab, found, spec.harmonics, out)
    return summary, paths
