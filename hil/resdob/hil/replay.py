"""Replay a run log: re-run observer, residual and filter on the logged inputs, and check safety.

:func:`replay_log` rebuilds the method from the configuration stored in the log,
feeds it the logged states, policy actions and observer operations as fast as
it can, and compares its outputs with the logged ones. :func:`check_log` adds
the safety checks of ``resdob hil replay --check``, computed from the raw CAN
frames rather than from the harness's own bookkeeping:

* no barrier below ``−tol`` at a step whose filter result was feasible;
* the car was never driven (SET_RPM) on stale telemetry;
* whenever telemetry went stale, SET_CURRENT_BRAKE and an engaged ESTOP went
  out within one period of the timeout expiring;
* after the host engaged an e-stop, no non-zero SET_RPM until it was cleared;
* a car-side e-stop was answered by a brake within one period;
* every frame the host sent decodes under the DBC.

Both read a log as untrusted input: every field is type-checked before use
(a malformed log is a :class:`~resdob.hil.log.LogFormatError`: one line, exit
2 from the CLI), a log with no control steps is refused, and the records of
each step are cross-checked against its ``/hil/timing`` record — a step that
ran the method but lacks its state, actions, barriers or DOB record fails the
check (``records_complete``), so deleting records cannot hide a violation.
"""

from __future__ import annotations

import bisect
import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from resdob.core import ResdobError, SafetyContext, TimeNs, config_from_dict
from resdob.firmware_bridge import CAR_TX, HOST_TX, CanFrame, Codec, FrameRejected
from resdob.hil.harness import CONTROL_MODES, TELEMETRY, HarnessConfig, ResidualTrainer
from resdob.hil.log import LogData, LogFormatError, LogMessage, as_float, read_log
from resdob.hil.methods import build_method, method_config_from_dict
from resdob.sim import arena


def _vec(v: Any) -> np.ndarray:
    try:
        return np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):  # "inf"/"nan" strings from the non-finite encoding
        return np.asarray([as_float(a) for a in v], dtype=np.float64)


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest absolute difference, with matching infinities counted as equal."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return math.inf
    both_inf = np.isinf(a) & np.isinf(b) & (np.sign(a) == np.sign(b))
    with np.errstate(invalid="ignore"):
        d = np.where(both_inf, 0.0, np.abs(a - b))
    d = np.where(np.isnan(d), math.inf, d)
    return float(d.max()) if d.size else 0.0


@dataclass
class ReplayReport:
    """What a replay found.

    Attributes:
        path: The log.
        steps: Control steps replayed.
        log_duration_s: Log time covered.
        wall_s: Replay wall time.
        max_diff: Largest |replayed − logged| per output (u, d_hat, bound, barriers).
        tolerance: Tolerance the outputs were compared with.
        failures: Every failed check, one line each.
        checks: Check name → passed.
        stats: Counts (feasible steps, min barrier, stale episodes, ...).
    """

    path: Path
    steps: int = 0
    log_duration_s: float = 0.0
    wall_s: float = 0.0
    max_diff: dict[str, float] = field(default_factory=dict)
    tolerance: float = 1e-6
    failures: list[str] = field(default_factory=list)
    checks: dict[str, bool] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def speed_x_realtime(self) -> float:
        """Log time replayed per wall second."""
        return self.log_duration_s / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def ok(self) -> bool:
        """No failures."""
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "path": str(self.path),
            "steps": self.steps,
            "log_duration_s": self.log_duration_s,
            "wall_s": self.wall_s,
            "speed_x_realtime": self.speed_x_realtime,
            "max_diff": self.max_diff,
            "tolerance": self.tolerance,
            "checks": self.checks,
            "failures": self.failures,
            "stats": self.stats,
            "ok": self.ok,
        }


# --- typed reading of an untrusted log ---------------------------------------------------------

_NON_FINITE = ("inf", "-inf", "nan")
_MAX_VEC = 4096


def _is_num(v: Any) -> bool:
    return (isinstance(v, int | float) and not isinstance(v, bool)) or (isinstance(v, str) and v in _NON_FINITE)


def _check(kind: str, v: Any) -> bool:
    """Whether ``v`` is a JSON value of ``kind`` (a trailing ``?`` also allows null)."""
    if kind.endswith("?"):
        return v is None or _check(kind[:-1], v)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == "num":
        return _is_num(v)
    if kind == "bool":
        return isinstance(v, bool)
    if kind == "str":
        return isinstance(v, str)
    if kind == "vec":
        return isinstance(v, list) and len(v) <= _MAX_VEC and all(_is_num(a) for a in v)
    raise AssertionError(kind)


FIELDS: dict[str, dict[str, str]] = {
    "/hil/timing": {"t_ns": "int", "step": "int", "mode": "str", "period_ns": "int"},
    "/hil/state": {"step": "int", "t_ns": "int", "x": "vec", "fresh": "bool?", "t_meas_ns": "int?", "u_prev": "vec?"},
    "/hil/policy_action": {"step": "int", "u": "vec"},
    "/hil/filtered_action": {"step": "int", "u": "vec", "feasible": "bool"},
    "/hil/dob": {"step": "int", "op": "str?", "t_op_ns": "int?", "d_hat": "vec", "bound": "num"},
    "/hil/barriers": {"step": "int", "h": "vec"},
    "/hil/learning": {"step": "int", "kind": "str"},
    "/can/rx": {"id": "int", "extended": "bool", "data": "str", "t_ns": "int"},
}
FIELDS["/can/tx"] = FIELDS["/can/rx"]
"""The fields replay and the checks read, per topic, and their JSON types."""


def _record(m: LogMessage, path: Path) -> dict[str, Any]:
    """``m``'s payload, its fields type-checked against :data:`FIELDS`.

    Raises:
        LogFormatError: A missing or mistyped field (one line naming topic, step and field).
    """
    d = m.data
    for key, kind in FIELDS.get(m.topic, {}).items():
        v = d.get(key)
        if not _check(kind, v):
            step = d.get("step") if _check("int", d.get("step")) else "?"
            got = type(v).__name__ if key in d else "missing"
            raise LogFormatError(f"{path}: {m.topic} (step {step}): field {key!r} must be {kind}, got {got}")
    return d


def _by_step(log: LogData, topic: str, duplicates: list[str] | None = None) -> dict[int, dict[str, Any]]:
    """Type-checked records of ``topic`` by step; a step logged twice is noted in ``duplicates``."""
    out: dict[int, dict[str, Any]] = {}
    for m in log.messages(topic):
        d = _record(m, log.path)
        k = int(d["step"])
        if k in out and duplicates is not None:
            duplicates.append(f"step {k}: two {topic} records")
        out[k] = d
    return out


def _frame(m: LogMessage, path: Path) -> CanFrame:
    d = _record(m, path)
    try:
        return CanFrame.from_json(d)
    except (ValueError, ResdobError) as err:
        raise LogFormatError(f"{path}: {m.topic} at log time {m.log_time_ns} ns: not a CAN frame ({err})") from err


def _meta_dict(log: LogData, key: str) -> dict[str, Any]:
    raw = log.meta(key)
    if not isinstance(raw, dict):
        raise LogFormatError(
            f"{log.path}: no resdob {key} in the log metadata (got {type(raw).__name__}); not a resdob HIL log?"
        )
    return raw


def _config(log: LogData, key: str, cls: type[Any]) -> Any:
    raw = _meta_dict(log, key)
    try:
        return config_from_dict(cls, raw)
    except (ResdobError, TypeError, ValueError, KeyError, OverflowError) as err:
        raise LogFormatError(f"{log.path}: stored {key} is invalid: {str(err).splitlines()[0][:300]}") from err


_SHAPES = {
    "/hil/state": (("x", "n"), ("u_prev", "m")),
    "/hil/policy_action": (("u", "m"),),
    "/hil/filtered_action": (("u", "m"),),
    "/hil/dob": (("d_hat", "n"),),
    "/hil/barriers": (("h", "specs"),),
}


def _check_shapes(path: Path, tables: dict[str, dict[int, dict[str, Any]]], sizes: dict[str, int]) -> None:
    """Vectors have the sizes of the rebuilt method (state ``n``, control ``m``, one barrier per spec)."""
    for topic, fields in _SHAPES.items():
        for k, d in tables.get(topic, {}).items():
            for key, dim in fields:
                v = d.get(key)
                if v is not None and len(v) != sizes[dim]:
                    raise LogFormatError(
                        f"{path}: {topic} (step {k}): {key!r} has {len(v)} entries, the method's {dim} is {sizes[dim]}"
                    )
        if topic == "/hil/dob":
            for k, d in tables.get(topic, {}).items():
                op = d.get("op") or "update"
                if op not in ("reset", "update", "hold") or (op != "hold" and d.get("t_op_ns") is None):
                    raise LogFormatError(f"{path}: /hil/dob (step {k}): op {op!r} without a valid t_op_ns")
    for k, d in tables.get("/hil/state", {}).items():
        if d.get("fresh") and d.get("t_meas_ns") is None:
            raise LogFormatError(f"{path}: /hil/state (step {k}): a fresh measurement without t_meas_ns")


def _check_records(
    log: LogData, report: ReplayReport, tables: dict[str, dict[int, dict[str, Any]]], duplicates: list[str]
) -> None:
    """Every step that ran the method has each record it writes; nothing outside the timing records."""
    timing = tables["/hil/timing"]
    problems = list(duplicates)
    ks = sorted(timing)
    if ks != list(range(ks[0], ks[0] + len(ks))):
        gaps = sorted(set(range(ks[0], ks[-1] + 1)) - set(ks))
        problems.append(f"{len(gaps)} steps have no /hil/timing record (first: step {gaps[0]})")
    for k in ks:
        if timing[k]["mode"] not in CONTROL_MODES:
            continue
        for topic, table in tables.items():
            if topic != "/hil/timing" and k not in table:
                problems.append(f"step {k} ({timing[k]['mode']}): no {topic} record")
    for topic, table in tables.items():
        stray = sorted(set(table) - set(timing))
        if stray:
            problems.append(f"{len(stray)} {topic} records for steps without a timing record (first: step {stray[0]})")
    report.checks["records_complete"] = not problems
    report.stats["record_problems"] = len(problems)
    for msg in problems[:10]:
        report.failures.append(f"records: {msg}")


def replay_log(path: str | Path | LogData, *, tolerance: float = 1e-6, max_failures: int = 20) -> ReplayReport:
    """Re-run observer, residual and filter on a log; compare with what was logged.

    Raises:
        LogReadError: The log is truncated or corrupt (message says how far it read).
        ResdobError: The log lacks the metadata needed to rebuild the method.
    """
    log = path if isinstance(path, LogData) else read_log(path)
    report = ReplayReport(path=log.path, tolerance=tolerance)
    if not (isinstance(tolerance, int | float) and math.isfinite(tolerance) and tolerance >= 0):
        raise ResdobError(f"replay: tolerance must be a finite number ≥ 0, got {tolerance!r}")
    hcfg = _config(log, "harness_config", HarnessConfig)
    raw_method = _meta_dict(log, "method_config")
    if not log.messages("/hil/timing"):
        raise LogFormatError(f"{log.path}: no control steps (no /hil/timing records): an empty or cut log")
    try:
        # old logs store the car's former option names: method_config_from_dict maps them
        method = build_method(method_config_from_dict(raw_method, hcfg.period_ns), hcfg.period_ns)
    except (ResdobError, TypeError, ValueError, KeyError, OverflowError) as err:
        # config_from_dict does not check field types: a wrong one surfaces while building
        raise LogFormatError(f"{log.path}: stored method_config is invalid: {str(err).splitlines()[0][:300]}") from err
    trainer = (
        ResidualTrainer(method.residual, hcfg.train_every, hcfg.train_batch, method.input_lag)
        if method.residual is not None and hcfg.train_every > 0
        else None
    )
    # real-time runs train the residual in a background thread: the log says when each
    # update's weights were swapped in, and replay swaps them in at those same steps
    background = log.meta("learn_in_background", False) is True and trainer is not None
    swaps: dict[int, int] = {}
    learner = None
    snapshots: dict[int, Any] = {}
    if background:
        for m in log.messages("/hil/learning"):
            lrec = _record(m, log.path)
            if lrec["kind"] == "residual_swap":
                if not _check("int", lrec.get("n")):
                    raise LogFormatError(
                        f"{log.path}: /hil/learning residual_swap (step {lrec['step']}): 'n' must be int"
                    )
                swaps[int(lrec["step"])] = int(lrec["n"])
        learner = copy.deepcopy(method.residual)
    submitted = 0
    duplicates: list[str] = []
    timing_by_step = _by_step(log, "/hil/timing", duplicates)
    states = _by_step(log, "/hil/state", duplicates)
    noms = _by_step(log, "/hil/policy_action", duplicates)
    filt = _by_step(log, "/hil/filtered_action", duplicates)
    dobs = _by_step(log, "/hil/dob", duplicates)
    bars = _by_step(log, "/hil/barriers", duplicates)
    tables = {"/hil/timing": timing_by_step, "/hil/state": states, "/hil/policy_action": noms}
    tables["/hil/filtered_action"] = filt
    if method.safety_filter is not None:
        tables["/hil/barriers"] = bars
    if method.observer is not None:
        tables["/hil/dob"] = dobs
    sizes = {"n": method.model.state_dim, "m": method.model.control_dim, "specs": len(method.specs)}
    _check_shapes(log.path, {**tables, "/hil/barriers": bars, "/hil/dob": dobs}, sizes)
    _check_records(log, report, tables, duplicates)
    maxd = {"u": 0.0, "d_hat": 0.0, "bound": 0.0, "barriers": 0.0}
    t0 = time.perf_counter()
    steps = sorted(states)

    def fail(msg: str) -> None:
        if len(report.failures) < max_failures:
            report.failures.append(msg)

    pending: list[tuple[int, np.ndarray, np.ndarray, SafetyContext]] = []
    flt = method.safety_filter

    def flush() -> None:
        """Filter the pending steps in one batch (same results as one call each)."""
        if not pending or flt is None:
            pending.clear()
            return
        xs = np.stack([p[1] for p in pending])
        us = np.stack([p[2] for p in pending])
        batch = flt.filter_batch(xs, us, [p[3] for p in pending])
        u_r, h_r, feas_r = batch.u, batch.barriers, np.asarray(batch.feasible, dtype=bool)
        ks = [p[0] for p in pending]
        maxd["u"] = max(maxd["u"], _diff(u_r, np.stack([_vec(filt[k]["u"]) for k in ks])))
        if all(k in bars for k in ks):
            maxd["barriers"] = max(maxd["barriers"], _diff(h_r, np.stack([_vec(bars[k]["h"]) for k in ks])))
        feas_l = np.array([bool(filt[k]["feasible"]) for k in ks], dtype=bool)
        for i in np.flatnonzero(feas_r != feas_l):
            fail(f"step {ks[i]}: replayed feasible={bool(feas_r[i])}, logged {bool(feas_l[i])}")
        pending.clear()

    for k in steps:
        if k in swaps and swaps[k] in snapshots:
            flush()  # steps before the swap saw the old residual
            method.residual.adopt(snapshots.pop(swaps[k]))  # type: ignore[union-attr]
            snapshots = {n: v for n, v in snapshots.items() if n > swaps[k]}
        st = states[k]
        x = _vec(st["x"])
        t = int(st["t_ns"])
        u_prev = None if st.get("u_prev") is None else _vec(st["u_prev"])
        est = None
        if method.observer is not None:
            d = dobs.get(k)
            if d is None:
                fail(f"step {k}: DOB method but no /hil/dob record")
                continue
            op = d.get("op") or "update"
            if op == "reset":
                method.observer.reset(int(d["t_op_ns"]), x)
                est = method.observer.estimate
            elif op == "update":
                if u_prev is None:
                    fail(f"step {k}: observer update without the previous control in the log")
                    continue
                est = method.observer.update(int(d["t_op_ns"]), x, u_prev)
            else:
                est = method.observer.estimate
            maxd["d_hat"] = max(maxd["d_hat"], _diff(est.d_hat, _vec(d["d_hat"])))
            maxd["bound"] = max(maxd["bound"], _diff(np.atleast_1d(est.bound), np.atleast_1d(as_float(d["bound"]))))
        if trainer is not None and st.get("fresh") and background:
            batch = trainer.collect(int(st["t_meas_ns"]), x, u_prev)
            if batch is not None and learner is not None:
                learner.update(batch)
                submitted += 1
                if submitted in swaps.values():
                    snapshots[submitted] = copy.deepcopy(learner)
        elif trainer is not None and st.get("fresh"):
            if trainer.would_update(int(st["t_meas_ns"]), u_prev):
                flush()  # steps before the update saw the old residual
            trainer.observe(int(st["t_meas_ns"]), x, u_prev)
        if flt is None or k not in noms or k not in filt:
            continue
        pending.append((k, x, _vec(noms[k]["u"]), SafetyContext(specs=arena.SPECS, t_ns=t, disturbance=est)))
    flush()
    report.wall_s = time.perf_counter() - t0
    report.steps = len(steps)
    timing = log.messages("/hil/timing")
    if timing:
        report.log_duration_s = (timing[-1].log_time_ns - timing[0].log_time_ns) / 1e9 + 1.0 / hcfg.rate_hz
    report.max_diff = maxd
    for name, dv in maxd.items():
        if not dv <= tolerance:
            fail(f"replayed {name} differs from the log by {dv:.3g} (> tolerance {tolerance:g})")
    report.checks["replay_matches"] = all(dv <= tolerance for dv in maxd.values())
    return report


def check_log(path: str | Path, *, tolerance: float = 1e-6, barrier_tol: float = 1e-3) -> ReplayReport:
    """:func:`replay_log` plus the safety and watchdog checks (see the module docstring)."""
    if not (isinstance(barrier_tol, int | float) and math.isfinite(barrier_tol) and barrier_tol >= 0):
        raise ResdobError(f"replay: barrier tolerance must be a finite number ≥ 0, got {barrier_tol!r}")
    log = read_log(path)
    report = replay_log(log, tolerance=tolerance)
    hcfg = _config(log, "harness_config", HarnessConfig)
    cid = hcfg.controller_id
    period, stale = hcfg.period_ns, hcfg.stale_timeout_ns
    n_before = len(report.failures)

    def fail(name: str, msg: str) -> None:
        report.checks[name] = False
        if len(report.failures) < 40:
            report.failures.append(msg)

    # 1. barriers while feasible
    report.checks["barriers"] = True
    filt = _by_step(log, "/hil/filtered_action")
    min_h = math.inf
    feasible_steps = 0
    for k, bar in _by_step(log, "/hil/barriers").items():
        h = _vec(bar["h"])
        if k in filt and filt[k]["feasible"] and h.size:
            feasible_steps += 1
            min_h = min(min_h, float(h.min()))
            if h.min() < -barrier_tol:
                fail("barriers", f"step {k}: barrier {h.min():.4g} < -{barrier_tol:g} while the filter was feasible")
    report.stats["feasible_steps"] = feasible_steps
    report.stats["min_barrier"] = min_h

    # 2-5. watchdogs, from the raw frames
    host_rx = Codec(controller_id=cid, accept=CAR_TX)
    car_rx = Codec(controller_id=cid, accept=HOST_TX)
    events: list[tuple[TimeNs, int, str, Any]] = []  # (t, order, kind, payload); rx before tx at equal t
    estop_id = host_rx.bus_id("ESTOP")
    for m in log.messages("/can/rx"):
        fr = _frame(m, log.path)
        try:
            dec = host_rx.decode(fr)
        except FrameRejected:
            if fr.arbitration_id == estop_id and not fr.is_extended_id:
                events.append((fr.t_ns, 0, "car_estop", None))  # a mangled e-stop frame is still an e-stop
            continue
        events.append((fr.t_ns, 0, "rx", dec))
    report.checks["tx_frames_decode"] = True
    for m in log.messages("/can/tx"):
        fr = _frame(m, log.path)
        try:
            dec = car_rx.decode(fr)
        except FrameRejected as err:
            fail("tx_frames_decode", f"t={fr.t_ns / 1e9:.3f} s: host sent an invalid frame: {err}")
            continue
        events.append((fr.t_ns, 1, "tx", dec))
    events.sort(key=lambda e: (e[0], e[1]))
    for name in ("never_drove_stale", "stale_reaction", "estop_respected", "car_estop_reaction", "certified_only"):
        report.checks[name] = True
    timing = log.messages("/hil/timing")
    # the harness clock (payload t_ns), not the MCAP log time, which newer logs offset to the wall clock
    step_t = [int(_record(m, log.path)["t_ns"]) for m in timing]
    step_k = [int(_record(m, log.path)["step"]) for m in timing]
    has_filter = bool(log.messages("/hil/barriers")) or any(
        f.get("solver") not in (None, "none") for f in filt.values()
    )
    start = step_t[0] if timing else (events[0][0] if events else 0)
    last = dict.fromkeys(TELEMETRY, start)  # "never received" counts from the start of the run
    episode: dict[str, Any] | None = None  # an open stale-telemetry episode
    estop_engaged = False
    car_estop_at: TimeNs | None = None
    stale_episodes = 0

    def age(t: TimeNs) -> TimeNs:
        return t - min(last.values())

    for t, _, kind, dec in events:
        t_stale = min(last.values()) + stale
        # frames keep their bus time, so some predate the first period: staleness is judged from
        # the first period on (before it the harness sent nothing, and could not react)
        if episode is None and t_stale < t and t >= start:
            episode = {"t": max(t_stale, start), "brake": False, "estop": False, "judged": False}
            stale_episodes += 1
        if episode is not None and not episode["judged"] and t > episode["t"] + period:
            episode["judged"] = True
            if not (episode["brake"] and episode["estop"]):
                fail(
                    "stale_reaction",
                    f"telemetry stale from {episode['t'] / 1e9:.3f} s but no brake + e-stop within one period",
                )
        if kind == "car_estop":
            if car_estop_at is None:
                car_estop_at = t
            continue
        if kind == "rx":
            if dec.name in TELEMETRY:
                last[dec.name] = t
                if episode is not None and age(t) <= stale:
                    episode = None
            if dec.name == "ESTOP" and dec["engaged"] >= 1 and car_estop_at is None:
                car_estop_at = t
            continue
        if dec.name == "VESC_SET_RPM" and abs(dec["erpm"]) > 0:
            i = bisect.bisect_right(step_t, t) - 1
            at = step_k[i] if i >= 0 else None
            if at is None or at not in filt:
                fail(
                    "certified_only", f"t={t / 1e9:.3f} s: SET_RPM {dec['erpm']:.0f} outside a step that ran the method"
                )
            elif has_filter and not filt[at]["feasible"]:
                fail(
                    "certified_only",
                    f"step {at}: SET_RPM {dec['erpm']:.0f} sent for an action the filter did not certify",
                )
            if age(t) > stale:
                fail(
                    "never_drove_stale",
                    f"t={t / 1e9:.3f} s: SET_RPM {dec['erpm']:.0f} sent on telemetry {age(t) / 1e6:.1f} ms old",
                )
            if estop_engaged:
                fail("estop_respected", f"t={t / 1e9:.3f} s: SET_RPM {dec['erpm']:.0f} sent during an e-stop")
            if car_estop_at is not None and t > car_estop_at + period:
                fail("car_estop_reaction", f"t={t / 1e9:.3f} s: still driving after the car's e-stop")
                car_estop_at = None
        elif dec.name == "VESC_SET_CURRENT_BRAKE":
            if episode is not None and t <= episode["t"] + period:
                episode["brake"] = True
            if car_estop_at is not None and t <= car_estop_at + period:
                car_estop_at = None
        elif dec.name == "ESTOP":
            estop_engaged = dec["engaged"] >= 1
            if estop_engaged and episode is not None and t <= episode["t"] + period:
                episode["estop"] = True
    report.stats["stale_episodes"] = stale_episodes
    report.stats["new_failures"] = len(report.failures) - n_before
    return report


def summarise(report: ReplayReport, echo: Callable[[str], None] = print) -> None:
    """Print a human-readable replay report."""
    echo(
        f"replayed {report.steps} steps ({report.log_duration_s:.2f} s of log) in {report.wall_s:.3f} s "
        f"= {report.speed_x_realtime:.0f}x real time"
    )
    diffs = ", ".join(f"{k} {v:.2g}" for k, v in report.max_diff.items())
    echo(f"max |replayed - logged|: {diffs} (tolerance {report.tolerance:g})")
    for name, ok in report.checks.items():
        echo(f"  {'ok  ' if ok else 'FAIL'} {name}")
    for f in report.failures:
        echo(f"  - {f}")
