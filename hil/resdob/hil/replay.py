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
"""

from __future__ import annotations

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
from resdob.hil.harness import TELEMETRY, HarnessConfig, ResidualTrainer
from resdob.hil.log import LogData, as_float, read_log
from resdob.hil.methods import build_layer, method_config_from_dict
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


def _by_step(log: LogData, topic: str) -> dict[int, dict[str, Any]]:
    return {int(m.data["step"]): m.data for m in log.messages(topic) if "step" in m.data}


def replay_log(path: str | Path | LogData, *, tolerance: float = 1e-6, max_failures: int = 20) -> ReplayReport:
    """Re-run observer, residual and filter on a log; compare with what was logged.

    Raises:
        LogReadError: The log is truncated or corrupt (message says how far it read).
        ResdobError: The log lacks the metadata needed to rebuild the method.
    """
    log = path if isinstance(path, LogData) else read_log(path)
    report = ReplayReport(path=log.path, tolerance=tolerance)
    mc = log.meta("method_config")
    hc = log.meta("harness_config")
    if mc is None or hc is None:
        raise ResdobError(f"{log.path}: no resdob method/harness config in the log metadata; not a resdob HIL log?")
    hcfg = config_from_dict(HarnessConfig, hc)
    method = build_layer(method_config_from_dict(mc, hcfg.period_ns), hcfg.period_ns)
    trainer = (
        ResidualTrainer(method.residual, hcfg.train_every, hcfg.train_batch)
        if method.residual is not None and hcfg.train_every > 0
        else None
    )
    # real-time runs train the residual in a background thread: the log says when each
    # update's weights were swapped in, and replay swaps them in at those same steps
    background = bool(log.meta("learn_in_background", False)) and trainer is not None
    swaps: dict[int, int] = {}
    learner = None
    snapshots: dict[int, Any] = {}
    if background:
        for m in log.messages("/hil/learning"):
            if m.data.get("kind") == "residual_swap":
                swaps[int(m.data["step"])] = int(m.data["n"])
        learner = copy.deepcopy(method.residual)
    submitted = 0
    states = _by_step(log, "/hil/state")
    noms = _by_step(log, "/hil/policy_action")
    filt = _by_step(log, "/hil/filtered_action")
    dobs = _by_step(log, "/hil/dob")
    bars = _by_step(log, "/hil/barriers")
    maxd = {"u": 0.0, "d_hat": 0.0, "bound": 0.0, "barriers": 0.0}
    t0 = time.perf_counter()
    steps = sorted(states)

    def fail(msg: str) -> None:
        if len(report.failures) < max_failures:
            report.failures.append(msg)

    pending: list[tuple[int, np.ndarray, np.ndarray, SafetyContext]] = []
    flt = method.filter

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
            op = d.get("op", "update")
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
    log = read_log(path)
    report = replay_log(log, tolerance=tolerance)
    hcfg = config_from_dict(HarnessConfig, log.meta("harness_config"))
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
    for m in log.messages("/hil/barriers"):
        k = int(m.data["step"])
        h = _vec(m.data["h"])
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
    for m in log.messages("/can/rx"):
        fr = CanFrame.from_json(m.data)
        try:
            dec = host_rx.decode(fr)
        except FrameRejected:
            continue
        events.append((fr.t_ns, 0, "rx", dec))
    report.checks["tx_frames_decode"] = True
    for m in log.messages("/can/tx"):
        fr = CanFrame.from_json(m.data)
        try:
            dec = car_rx.decode(fr)
        except FrameRejected as err:
            fail("tx_frames_decode", f"t={fr.t_ns / 1e9:.3f} s: host sent an invalid frame: {err}")
            continue
        events.append((fr.t_ns, 1, "tx", dec))
    events.sort(key=lambda e: (e[0], e[1]))
    for name in ("never_drove_stale", "stale_reaction", "estop_respected", "car_estop_reaction"):
        report.checks[name] = True
    timing = log.messages("/hil/timing")
    # the harness clock (payload t_ns), not the MCAP log time, which newer logs offset to the wall clock
    start = int(timing[0].data["t_ns"]) if timing else (events[0][0] if events else 0)
    last = dict.fromkeys(TELEMETRY, start)  # "never received" counts from the start of the run
    episode: dict[str, Any] | None = None  # an open stale-telemetry episode
    estop_engaged = False
    car_estop_at: TimeNs | None = None
    stale_episodes = 0

    def age(t: TimeNs) -> TimeNs:
        return t - min(last.values())

    for t, _, kind, dec in events:
        t_stale = min(last.values()) + stale
        if episode is None and t_stale < t:
            episode = {"t": t_stale, "brake": False, "estop": False, "judged": False}
            stale_episodes += 1
        if episode is not None and not episode["judged"] and t > episode["t"] + period:
            episode["judged"] = True
            if not (episode["brake"] and episode["estop"]):
                fail(
                    "stale_reaction",
                    f"telemetry stale from {episode['t'] / 1e9:.3f} s but no brake + e-stop within one period",
                )
        if kind == "rx":
            if dec.name in TELEMETRY:
                last[dec.name] = t
                if episode is not None and age(t) <= stale:
                    episode = None
            if dec.name == "ESTOP" and dec["engaged"] >= 1 and car_estop_at is None:
                car_estop_at = t
            continue
        if dec.name == "VESC_SET_RPM" and abs(dec["erpm"]) > 0:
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
