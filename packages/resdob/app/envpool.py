"""A pool of environments stepped together, in this process or in worker processes.

Unlike ``gymnasium.vector``, the pool hands back each env's own ``info`` dict
(the safety stack needs the per-env :class:`~resdob.core.SafetyContext` and true
state), and resets an env in the same call as the step that ended its episode,
returning both the final and the new first observation. :class:`PoolVecEnv`
puts such a pool behind :class:`resdob.core.VecEnv`, the interface the training
loop steps.

Worker processes (``workers > 0``) use the ``spawn`` start method and build
their envs from a picklable factory; each env is still seeded and stepped
exactly as in-process, so results do not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from resdob.core import (
    ControlAffineModel,
    FloatArray,
    ResdobError,
    SafetyContext,
    SafetySpec,
    SafetyStep,
    ns_to_seconds,
)
from resdob.core.vecenv import SpecArrays, VecEnvMeta, VecReset, VecStepResult


@dataclass(frozen=True)
class EnvMeta:
    """What the safety stack reads from ``env.unwrapped`` (the same for every env of a pool)."""

    nominal_model: ControlAffineModel
    robot_radius: float
    dt_s: float
    obs_dim: int


@dataclass
class PoolStep:
    """One env's step. ``reset`` holds ``(obs, info)`` of the next episode when this step ended one."""

    obs: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]
    reset: tuple[np.ndarray, dict[str, Any]] | None = None


def _flat(obs: Any) -> np.ndarray:
    return np.asarray(obs, dtype=np.float64).reshape(-1)


def meta_of(env: Any) -> EnvMeta:
    """Read :class:`EnvMeta` from a resdob env."""
    base = env.unwrapped
    return EnvMeta(
        nominal_model=base.nominal_model,
        robot_radius=float(base.robot_radius),
        dt_s=ns_to_seconds(int(base.dt_ns)),
        obs_dim=int(np.prod(env.observation_space.shape)),
    )


class _Shard:
    """Envs of one process, with episode-length bookkeeping and auto-reset."""

    def __init__(self, envs: list[Any], episode_length: int) -> None:
        self.envs = envs
        self.length = episode_length
        self.ep_len = [0] * len(envs)

    def reset(self, seeds: Sequence[int | None]) -> list[tuple[np.ndarray, dict[str, Any]]]:
        out = []
        for k, (env, seed) in enumerate(zip(self.envs, seeds)):
            obs, info = env.reset(seed=seed)
            self.ep_len[k] = 0
            out.append((_flat(obs), info))
        return out

    def step(self, actions: np.ndarray) -> list[PoolStep]:
        out = []
        for k, env in enumerate(self.envs):
            obs, r, term, trunc, info = env.step(actions[k])
            self.ep_len[k] += 1
            step = PoolStep(_flat(obs), float(r), bool(term), bool(trunc), info)
            if term or trunc or self.ep_len[k] >= self.length:
                step.truncated = not step.terminated
                nobs, ninfo = env.reset()
                self.ep_len[k] = 0
                step.reset = (_flat(nobs), ninfo)
            out.append(step)
        return out

    def render(self, k: int) -> Any:
        return self.envs[k].render()

    def close(self) -> None:
        for env in self.envs:
            env.close()


class InProcessPool:
    """All envs in this process."""

    def __init__(self, factory: Callable[[], Any], num_envs: int, episode_length: int) -> None:
        envs = [factory() for _ in range(num_envs)]
        self.meta = meta_of(envs[0])
        self.num_envs = num_envs
        self._shard = _Shard(envs, episode_length)

    def reset(self, seeds: Sequence[int | None]) -> list[tuple[np.ndarray, dict[str, Any]]]:
        """Reset every env with its seed."""
        return self._shard.reset(seeds)

    def step(self, actions: np.ndarray) -> list[PoolStep]:
        """Step every env with its row of ``actions``."""
        return self._shard.step(actions)

    def render(self, i: int) -> Any:
        """``env[i].render()``."""
        return self._shard.render(i)

    def close(self) -> None:
        """Close the envs."""
        self._shard.close()


def _worker(conn: Connection, factory: Callable[[], Any], count: int, episode_length: int) -> None:
    import signal

    from resdob.app.threads import limit_blas_threads

    # Ctrl-C reaches the whole process group; the trainer decides what it means (finish the
    # epoch, then close this pool), so a worker must not die under it mid-rollout.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    limit_blas_threads(1)
    shard = _Shard([factory() for _ in range(count)], episode_length)
    conn.send(("ready", meta_of(shard.envs[0])))
    try:
        while True:
            cmd, arg = conn.recv()
            try:
                if cmd == "reset":
                    conn.send(("ok", shard.reset(arg)))
                elif cmd == "step":
                    conn.send(("ok", shard.step(arg)))
                elif cmd == "render":
                    conn.send(("ok", shard.render(arg)))
                elif cmd == "close":
                    shard.close()
                    conn.send(("ok", None))
                    return
            except Exception as err:
                conn.send(("error", f"{type(err).__name__}: {err}"))
    except (EOFError, KeyboardInterrupt):
        return


class SubprocessPool:
    """Envs split over ``workers`` processes (contiguous shards), stepped in parallel.

    Args:
        factory: Picklable zero-argument callable building one env.
        num_envs: Total envs.
        episode_length: Auto-reset after this many steps.
        workers: Processes (≤ ``num_envs``).
    """

    def __init__(self, factory: Callable[[], Any], num_envs: int, episode_length: int, workers: int) -> None:
        workers = max(1, min(workers, num_envs))
        ctx = mp.get_context("spawn")
        base, extra = divmod(num_envs, workers)
        self.counts = [base + (1 if w < extra else 0) for w in range(workers)]
        self.num_envs = num_envs
        self._conns: list[Connection] = []
        self._procs = []
        for count in self.counts:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, factory, count, episode_length), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        metas = [self._recv(c) for c in self._conns]
        self.meta: EnvMeta = metas[0]

    @staticmethod
    def _recv(conn: Connection) -> Any:
        status, value = conn.recv()
        if status == "error":
            raise ResdobError(f"env worker failed: {value}")
        return value

    def _split(self, items: Any) -> list[Any]:
        out, o = [], 0
        for c in self.counts:
            out.append(items[o : o + c])
            o += c
        return out

    def reset(self, seeds: Sequence[int | None]) -> list[tuple[np.ndarray, dict[str, Any]]]:
        """Reset every env with its seed."""
        for conn, part in zip(self._conns, self._split(list(seeds))):
            conn.send(("reset", list(part)))
        return [r for conn in self._conns for r in self._recv(conn)]

    def step(self, actions: np.ndarray) -> list[PoolStep]:
        """Step every env with its row of ``actions`` (workers run in parallel)."""
        for conn, part in zip(self._conns, self._split(np.asarray(actions))):
            conn.send(("step", part))
        return [r for conn in self._conns for r in self._recv(conn)]

    def render(self, i: int) -> Any:
        """``env[i].render()``."""
        w, o = 0, i
        while o >= self.counts[w]:
            o -= self.counts[w]
            w += 1
        self._conns[w].send(("render", o))
        return self._recv(self._conns[w])

    def close(self) -> None:
        """Stop the workers."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
                conn.recv()
            except (BrokenPipeError, EOFError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()


EnvPool = InProcessPool | SubprocessPool


class PoolVecEnv:
    """A pool of Gymnasium envs seen through :class:`resdob.core.VecEnv` (the Drake reference backend).

    Each row's ``info`` is read once, here, into arrays: the step's cost, true
    state and disturbance, and the safety sets as :class:`resdob.core.SpecArrays`
    (circles, moving ones included, then half-planes). While every env reports
    the same spec objects as in the previous call the previous arrays are
    returned again, so a static world costs no repacking.

    Args:
        pool: The envs (in this process or in workers); closed with this object.
        episode_length: The pool's time limit (reported in :attr:`meta`).
    """

    def __init__(self, pool: EnvPool, episode_length: int) -> None:
        self.pool = pool
        m = pool.meta
        self._meta = VecEnvMeta(
            nominal_model=m.nominal_model,
            robot_radius=m.robot_radius,
            dt_s=m.dt_s,
            obs_dim=m.obs_dim,
            episode_length=episode_length,
        )
        self._specs_key: tuple[Any, ...] | None = None
        self._specs: SpecArrays | None = None

    @property
    def num_envs(self) -> int:
        """``N``."""
        return int(self.pool.num_envs)

    @property
    def meta(self) -> VecEnvMeta:
        """Model, robot radius, control period, observation size, episode length."""
        return self._meta

    def _spec_arrays(self, contexts: Sequence[SafetyContext]) -> SpecArrays:
        key = tuple(c.specs for c in contexts)
        last = self._specs_key
        if self._specs is not None and last is not None and all(a is b for a, b in zip(last, key)):
            return self._specs
        self._specs_key, self._specs = key, spec_arrays(key)
        return self._specs

    def reset(self, seeds: Sequence[int | None]) -> VecReset:
        """Reset every env with its seed."""
        rows = [(obs, SafetyStep.from_info(info)) for obs, info in self.pool.reset(seeds)]
        return VecReset(
            obs=np.stack([o for o, _ in rows]),
            state=np.stack([s.state for _, s in rows]),
            specs=self._spec_arrays([s.context for _, s in rows]),
        )

    def step(self, u: FloatArray) -> VecStepResult:
        """Step every env with its row of ``u``; ended episodes are reset in the same call."""
        results = self.pool.step(np.asarray(u, dtype=np.float64))
        n = len(results)
        steps = [SafetyStep.from_info(r.info) for r in results]
        nxt = [SafetyStep.from_info(r.reset[1]) if r.reset is not None else s for r, s in zip(results, steps)]
        final_state = np.stack([s.state for s in steps])
        dist = np.full(final_state.shape, np.nan)
        for i, s in enumerate(steps):
            if s.disturbance is not None and s.disturbance.shape == dist.shape[1:]:
                dist[i] = s.disturbance
        return VecStepResult(
            obs=np.stack([r.reset[0] if r.reset is not None else r.obs for r in results]),
            reward=np.array([r.reward for r in results], dtype=np.float64),
            cost=np.array([s.cost for s in steps], dtype=np.float64),
            terminated=np.array([r.terminated for r in results], dtype=bool),
            truncated=np.array([r.reset is not None and not r.terminated for r in results], dtype=bool),
            state=np.stack([s.state for s in nxt]),
            final_obs=np.stack([r.obs for r in results]).reshape(n, -1),
            final_state=final_state,
            disturbance=dist,
            specs=self._spec_arrays([s.context for s in nxt]),
        )

    def render(self, i: int) -> Any:
        """``env[i].render()``."""
        return self.pool.render(i)

    def close(self) -> None:
        """Close the envs (and their worker processes)."""
        self.pool.close()


def spec_arrays(specs_per_env: Sequence[Sequence[SafetySpec]]) -> SpecArrays:
    """Per-env spec sequences as :class:`SpecArrays`: circles (static and moving) first, then half-planes.

    :func:`resdob.safety.pack_specs` already lays the specs out in that order, ``(cx, cy, vx, vy, r)``
    per circle and ``(nx, ny, 0, 0, offset)`` per plane; this only splits its array by kind.

    Raises:
        InvalidInputError: The envs differ in the kinds of specs or their order (or there is no env).
    """
    from resdob.safety import pack_specs

    packed = pack_specs(specs_per_env)
    d, kc = packed.data, packed.num_circles
    return SpecArrays(d[:, :kc, 0:2], d[:, :kc, 2:4], d[:, :kc, 4], d[:, kc:, 0:2], d[:, kc:, 4])
