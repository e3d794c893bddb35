"""HIL harness timing: loop jitter and telemetry→command latency at 100 Hz in real time, replay speed.

Real-time figures come from the harness and the emulated car running
concurrently on python-can's virtual bus (emulator in its own thread), both on
the monotonic clock. Two latencies are reported:

* *rx→tx*: from the harness taking a new POSE frame off the bus to its
  SET_RPM being on the bus — what the harness adds (target p99 ≤ 2 ms);
* *telemetry age at command*: from the emulator sending that POSE to the
  SET_RPM, which also includes waiting for the next 100 Hz tick (0–10 ms by
  design of a fixed-rate loop sampling 50 Hz telemetry).
"""

from __future__ import annotations

import time
import uuid

import numpy as np

from resdob.app.perf import Measurement, rate, time_per_call

DESCRIPTION = "HIL loop jitter, telemetry→command latency at 100 Hz (real time), codec and replay speed"
SUITE = "hil"


def _pct(name: str, unit: str, per_run: list[float], target: float | None = None, note: str = "") -> Measurement:
    return Measurement.from_samples(per_run, suite=SUITE, name=name, unit=unit, target=target, note=note)


def _realtime_run(seconds: float) -> dict[str, float]:
    from resdob.core import MonotonicClock
    from resdob.firmware_bridge import CanFrame
    from resdob.hil.emulator import CarEmulator, EmulatorConfig
    from resdob.hil.harness import Harness, HarnessConfig, StepOutcome, run_realtime
    from resdob.hil.methods import MethodConfig, WorldConfig, build_method, build_plant
    from resdob.hil.task import CommuteTask
    from resdob.hil.transport import CanBusTransport

    clock = MonotonicClock()
    ch = f"perf-{uuid.uuid4().hex[:10]}"
    host = CanBusTransport("virtual", ch, clock=clock)
    car = CanBusTransport("virtual", ch, clock=clock)
    task = CommuteTask()
    hcfg = HarnessConfig(rate_hz=100.0)
    harness = Harness(host, build_method(MethodConfig(), hcfg.period_ns, task), clock, hcfg, task=task)
    emu = CarEmulator(car, build_plant(WorldConfig()), clock, EmulatorConfig())
    pose_id = emu.codec.bus_id("POSE")
    pose_sent: dict[int, int] = {}

    def tap(direction: str, frame: CanFrame) -> None:
        if direction == "tx" and frame.arbitration_id == pose_id and not frame.is_extended_id:
            pose_sent[frame.data[6]] = frame.t_ns

    car.taps.append(tap)
    ages: list[int] = []

    def on_step(out: StepOutcome) -> None:
        if out.mode == "driving" and harness._fresh_this_step:
            ctr = int(harness._latest["POSE"]["counter"])
            if ctr in pose_sent:
                ages.append(out.sent[0].t_ns - pose_sent[ctr])

    emu.start()
    try:
        time.sleep(0.05)
        report = run_realtime(harness, int(seconds * 1e9), on_step=on_step)
    finally:
        emu.stop()
        harness.shutdown()
        host.close()
        car.close()
    jit = np.asarray(report.period_jitter_ns, dtype=float) / 1e3
    lat = np.asarray(harness.stats.latency_ns, dtype=float) / 1e3
    age = np.asarray(ages, dtype=float) / 1e3
    comp = np.asarray(harness.stats.compute_ns, dtype=float) / 1e3
    return {
        "jitter_p50": float(np.percentile(jit, 50)),
        "jitter_p99": float(np.percentile(jit, 99)),
        "lat_p50": float(np.percentile(lat, 50)) if lat.size else float("nan"),
        "lat_p99": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "age_p50": float(np.percentile(age, 50)) if age.size else float("nan"),
        "age_p99": float(np.percentile(age, 99)) if age.size else float("nan"),
        "compute_p50": float(np.percentile(comp, 50)),
        "missed": float(report.deadline_missed),
        "steps": float(report.steps),
    }


def _arena_checkpoint(path: str) -> str:
    """An (untrained) arena policy checkpoint with the training's layout and default PPO settings."""
    import torch

    from resdob.dynamics import F110Nominal
    from resdob.learning import CHECKPOINT_FORMAT, ActionMap, PolicyIO, PPOLagConfig, PPOLagrangian
    from resdob.sim import arena

    ppo = PPOLagConfig()
    amap = ActionMap(F110Nominal())
    agent = PPOLagrangian(arena.OBS_DIM, 2, ppo, seed=0)
    io = PolicyIO("resdob/F110Arena-v0", arena.OBS_DIM, 2, amap, 0.02, 500, ppo).to_dict()
    state = {
        "format": CHECKPOINT_FORMAT,
        "config": {},
        "epoch": 0,
        "steps": 0,
        "total_cost": 0.0,
        "agent": agent.state_dict(),
    }
    torch.save({**state, "residual": None, "policy_io": io}, path)
    return path


def _training_run(seconds: float, checkpoint: str, worker: str) -> dict[str, float]:
    """Real-time RES-DOB-CBF with on-car PPO-Lagrangian (update every 100 decisions) and residual training."""
    from resdob.hil.agent import PolicyConfig
    from resdob.hil.harness import HarnessConfig
    from resdob.hil.session import SessionSpec, run_session

    spec = SessionSpec(
        harness=HarnessConfig(train_every=10),
        policy=PolicyConfig(policy=f"checkpoint:{checkpoint}", train=True, update_every=100, worker=worker),  # type: ignore[arg-type]
        lockstep=False,
        duration_s=seconds,
    )
    s = run_session(spec)
    h = s["harness"]
    return {
        "p50": float(h["compute_p50_us"]),
        "p99": float(h["compute_p99_us"]),
        "max": float(h["compute_max_us"]),
        "missed": float(h["deadline_missed"]),
        "updates": float(s["learning"]["policy"]["updates"]),
    }


def _ci_log(name: str) -> str:
    from pathlib import Path

    root = Path(__file__).resolve().parents[4]
    path = root / "ci" / "logs" / name
    if not path.is_file():
        raise FileNotFoundError(f"{path} missing: run `bash ci/generate_logs.sh`")
    return str(path)


def run(quick: bool) -> list[Measurement]:
    """Measure; ``quick`` runs 1 × 2 s of real time instead of 3 × 5 s."""
    from resdob.firmware_bridge import CanFrame, Codec
    from resdob.hil.log import read_log
    from resdob.hil.replay import replay_log

    out: list[Measurement] = []
    codec = Codec(accept=None)
    frame = codec.encode("POSE", {"x": 1.234, "y": -0.5, "theta": 0.3, "counter": 7})
    raw = CanFrame(frame.arbitration_id, frame.data, False)
    out.append(
        time_per_call(
            lambda: codec.encode("POSE", {"x": 1.234, "y": -0.5, "theta": 0.3, "counter": 7}),
            suite=SUITE,
            name="codec encode POSE",
            repeats=5 if quick else 15,
        )
    )
    out.append(
        time_per_call(
            lambda: codec.decode(raw), suite=SUITE, name="codec decode+validate POSE", repeats=5 if quick else 15
        )
    )

    runs = [_realtime_run(2.0 if quick else 5.0) for _ in range(1 if quick else 3)]
    note = f"{int(runs[0]['steps'])} periods/run, emulator thread on the same virtual bus, RES-DOB-CBF"
    out.append(_pct("loop period jitter p50 @100 Hz", "us", [r["jitter_p50"] for r in runs], note=note))
    out.append(_pct("loop period jitter p99 @100 Hz", "us", [r["jitter_p99"] for r in runs], note=note))
    out.append(_pct("telemetry rx→command p50 @100 Hz", "us", [r["lat_p50"] for r in runs], note=note))
    out.append(_pct("telemetry rx→command p99 @100 Hz", "us", [r["lat_p99"] for r in runs], target=2000.0, note=note))
    out.append(
        _pct(
            "telemetry age at command p50",
            "us",
            [r["age_p50"] for r in runs],
            note="includes waiting for the next tick (50 Hz telemetry, 100 Hz loop)",
        )
    )
    out.append(
        _pct(
            "telemetry age at command p99",
            "us",
            [r["age_p99"] for r in runs],
            note="includes waiting for the next tick (50 Hz telemetry, 100 Hz loop)",
        )
    )
    out.append(_pct("deadline misses per run", "count", [r["missed"] for r in runs], note=note))

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        ckpt = _arena_checkpoint(str(Path(tmp) / "arena.pt"))
        for worker in ("thread", "inline"):
            tr = [_training_run(3.0 if quick else 10.0, ckpt, worker) for _ in range(1 if quick else 3)]
            tnote = (
                f"on-car PPO-Lag (update every 100 decisions, {tr[0]['updates']:.0f}/run) + residual every "
                f"10 measurements, updates {'in a background thread' if worker == 'thread' else 'inline, blocking'}"
            )
            for key, label in (("p50", "p50"), ("p99", "p99"), ("max", "max")):
                out.append(
                    _pct(f"control step {label} training ({worker}) @100 Hz", "us", [r[key] for r in tr], note=tnote)
                )
            out.append(_pct(f"deadline misses per run training ({worker})", "count", [r["missed"] for r in tr]))

    for name in ("commute_res_dob_cbf.mcap", "faults_dob_cbf.mcap"):
        path = _ci_log(name)
        log = read_log(path)
        duration = replay_log(log).log_duration_s

        def replay_only(log=log, duration=duration) -> int:
            replay_log(log)
            return round(duration * 1000)

        def end_to_end(path=path, duration=duration) -> int:
            replay_log(read_log(path))
            return round(duration * 1000)

        reps = 3 if quick else 7
        m = rate(
            replay_only,
            suite=SUITE,
            name=f"replay {name} (x real time)",
            repeats=reps,
            unit="ms log/s",
            note=f"{duration:.1f} s log; 1000 ms log/s = 1x real time",
        )
        out.append(_as_x(m, 50.0))
        m = rate(
            end_to_end,
            suite=SUITE,
            name=f"read+replay {name} (x real time)",
            repeats=reps,
            unit="ms log/s",
            note="including MCAP read and decode",
        )
        out.append(_as_x(m, 50.0))
    return out


def _as_x(m: Measurement, target: float) -> Measurement:
    """Rescale a "ms of log per s" rate to "× real time"."""
    return Measurement(
        suite=m.suite,
        name=m.name,
        unit="x",
        median=m.median / 1000.0,
        p10=m.p10 / 1000.0,
        p90=m.p90 / 1000.0,
        repeats=m.repeats,
        target=target,
        higher_is_better=True,
        note=m.note,
    )
