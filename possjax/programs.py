"""The compiled programs of a training run: init, chunk and evaluate, and the one cache that shares them.

Shape: `jit(shard_map(vmap(scan(block))))`. A block is `plan_every` env steps
(`train_every` for agents that do not plan), an iteration is `train_every` env steps
followed by one update. The lane axis (the seeds; in a sweep, variants × seeds, `possjax.sweep`)
is sharded across devices and vmapped within each; on CPU each device holds one lane,
which the program indexes instead of vmapping (see `possjax.devices`). The numeric
hyperparameters are an input of the program, one value per lane, so configs that
differ only in them share it. One chunk program serves the whole run: whether it learns
(the warm-up does not) and how many of its blocks it runs (the last chunk may be
shorter) are inputs.

Seeds run in lockstep, so every schedule counter (env steps, updates) is a Python
integer outside the vmapped state (`possjax.train`), and the program's branches (learn
or not, run a block or not) test unbatched inputs: a batched `lax.cond` (which runs
both branches) never occurs.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from collections import OrderedDict
from typing import Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
from jax.extend.core import jaxpr_as_fun
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P
from omegaconf import DictConfig, OmegaConf

from possjax import agents
from possjax import buffer as replay
from possjax import envs
from possjax import sweep
from possjax.types import Transition
from possjax.devices import seed_mesh

DIAGNOSE_KEY = 0x6D6E  # folded into a chunk's final key for `agent.diagnose`, leaving the training keys alone
# Folded into an env step's action key for the agent's optional `replay_mask` and `new_episode`: an agent without
# them draws exactly the keys it always did.
MASK_KEY, EPISODE_KEY = 0x6D61, 0x6570
# A greedy evaluation episode is cut here: an env without a time limit (env.time_limit=0) could run forever.
MAX_EVAL_STEPS = 10_000


class Runner(NamedTuple):
    """The whole training state of one seed (vmapped: every leaf gets a seed axis)."""

    agent: Any
    buffer: replay.ReplayBuffer
    env_state: Any
    obs: jax.Array
    key: jax.Array
    eval_key: jax.Array  # fixed per seed; evaluation at step t uses fold_in(eval_key, t)
    episode_return: jax.Array
    episode_length: jax.Array


def all_finite(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.array(True)


def when(condition, fn, runner):
    """`fn(runner)` -> (runner, out) where `condition` holds, else (runner unchanged, zeros shaped like out).

    For `lax.cond` on a program input. `fn` is traced once (its output's shape comes from the same trace):
    it may hold the MJX physics, whose trace alone takes a second or two.
    """
    closed, shapes = jax.make_jaxpr(fn, return_shape=True)(runner)
    tree = jax.tree.structure(shapes)
    zeros = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes[1])
    return jax.lax.cond(condition, lambda r: jax.tree.unflatten(tree, jaxpr_as_fun(closed)(*jax.tree.leaves(r))),
                        lambda r: (r, zeros), runner)


@dataclasses.dataclass(frozen=True, eq=False)
class Loop:
    """What one lane's traced functions share: the env, the algorithm with its config, and the block's shape."""

    env: Any
    env_params: Any
    algo: Any  # the agent module (possjax.agents.get)
    algo_cfg: Any  # the algo's typed config (`possjax.hyper`), its traced fields at the run's values
    eval_episodes: int

    @classmethod
    def of(cls, cfg: DictConfig) -> "Loop":
        env, env_params = envs.make(cfg.env.name, **envs.options(cfg.env))
        algo_cfg = agents.algo_config(cfg)  # every key of the algo's dataclass (an old run's config may lack one)
        return cls(env, env_params, agents.get(cfg.algo.name), algo_cfg, cfg.eval_episodes)

    @property
    def plans(self) -> bool:
        return agents.plan_every(self.algo_cfg) > 0

    @property
    def steps_per_block(self) -> int:
        return steps_per_block(self.algo_cfg)

    @property
    def iterations_per_block(self) -> int:
        return self.steps_per_block // self.algo_cfg.train_every

    def agent_of(self, hp):
        """The agent of one lane: the config with its numeric hyperparameters replaced by the lane's traced inputs."""
        return self.algo.make(self.env.spec, dataclasses.replace(self.algo_cfg, **hp))

    def init_seed(self, key, hp) -> Runner:
        agent = self.agent_of(hp)
        k_agent, k_env, k_loop, k_eval = jax.random.split(key, 4)
        agent_state = agent.init(k_agent)
        obs, env_state = self.env.reset(k_env, self.env_params)
        example_action = agent.act(agent_state, obs, k_loop, False)
        mask = None if agent.replay_mask is None else agent.replay_mask(k_loop)
        example = Transition(obs, example_action, jnp.float32(0), obs, jnp.bool_(False), jnp.bool_(False), mask)
        return Runner(agent_state, replay.init(example, self.algo_cfg.buffer_size), env_state, obs, k_loop, k_eval,
                      jnp.float32(0), jnp.int32(0))

    def env_step(self, agent, runner: Runner, keys):
        """One env step acting with exploration; the transition goes to the buffer."""
        k_act, k_env = keys
        action = agent.act(runner.agent, runner.obs, k_act, True)
        obs, env_state, reward, terminated, truncated, info = self.env.step(k_env, runner.env_state, action,
                                                                            self.env_params)
        # What the agent reads next: shaped as the spec says (checked while tracing, so free in the program).
        chex.assert_shape([obs, info["final_obs"]], self.env.spec.obs_shape)
        chex.assert_rank([reward, terminated, truncated], 0)
        mask = None if agent.replay_mask is None else agent.replay_mask(jax.random.fold_in(k_act, MASK_KEY))
        transition = Transition(runner.obs, action, reward, info["final_obs"], terminated, truncated, mask)
        done = terminated | truncated
        ep_return, ep_length = runner.episode_return + reward, runner.episode_length + 1
        agent_state = runner.agent
        if agent.new_episode is not None:
            after = agent.new_episode(agent_state, jax.random.fold_in(k_act, EPISODE_KEY))
            agent_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), after, agent_state)
        runner = runner._replace(
            agent=agent_state, buffer=replay.add(runner.buffer, transition), env_state=env_state, obs=obs,
            episode_return=jnp.where(done, 0.0, ep_return), episode_length=jnp.where(done, 0, ep_length))
        # The env's declared per-episode quantities, every step (the log keeps their values where `done`); an env
        # that declares none adds nothing to the program.
        per_episode = {name: info[name] for name in self.env.spec.episode_info}
        return runner, (done, ep_return, ep_length, per_episode)

    def learn_step(self, runner: Runner, update):
        """`update` (the agent's update or plan) on one batch sampled from the buffer."""
        key, k_sample, k_update = jax.random.split(runner.key, 3)
        batch = replay.sample(runner.buffer, k_sample, self.algo_cfg.batch_size)
        agent_state, metrics = update(runner.agent, batch, k_update)
        return runner._replace(agent=agent_state, key=key), metrics

    def iteration(self, agent, runner, _, learn):
        """`train_every` env steps, then (if `learn`) one update."""
        key, step_keys = jax.random.split(runner.key)
        # All keys of the iteration's env steps in one call: RNG calls dominate tiny CPU steps.
        step_keys = jax.random.split(step_keys, (self.algo_cfg.train_every, 2))
        runner, episodes = jax.lax.scan(functools.partial(self.env_step, agent), runner._replace(key=key),
                                        (step_keys[:, 0], step_keys[:, 1]))

        def learning(runner):
            runner, metrics = self.learn_step(runner, agent.update)
            if agent.episode_end is not None:  # e.g. a target update once per episode (the thesis code's)
                ended = episodes[0].any()
                after = agent.episode_end(runner.agent)
                runner = runner._replace(agent=jax.tree.map(lambda a, b: jnp.where(ended, a, b), after, runner.agent))
            return runner, metrics

        # `learn` is a program input (one value for all lanes, so this stays a branch under vmap): the
        # warm-up and the learning chunks are one compiled program.
        runner, metrics = when(learn, learning, runner)
        return runner, (episodes, metrics)

    def block(self, agent, runner, learn):
        """`plan_every / train_every` iterations (one if the agent never plans), then one planning update."""
        runner, (episodes, metrics) = jax.lax.scan(
            functools.partial(self.iteration, agent, learn=learn), runner, None, length=self.iterations_per_block)
        metrics = jax.tree.map(lambda m: m.mean(0), metrics)
        if self.plans:
            runner, plan_metrics = when(learn, lambda r: self.learn_step(r, agent.plan), runner)
            metrics.update({f"plan_{k}": v for k, v in plan_metrics.items()})
        # The metrics (a few scalars) are checked after every block: bad parameters show up in the next
        # block's loss, so a divergence is pinned to within one update. The whole agent state is checked
        # once per chunk (see chunk_seed): per block, its dozens of reductions cost ~10% of a DQN step.
        return runner, (jax.tree.map(lambda x: x.reshape(-1), episodes), metrics, all_finite(metrics))

    def chunk_seed(self, runner, hp, learn, num_blocks, max_blocks):
        """`num_blocks` (<= max_blocks, a program input) blocks; the outputs have max_blocks rows, zeros after
        num_blocks. One program runs the warm-up, every learning chunk and the shorter last one."""
        agent = self.agent_of(hp)
        runner, (episodes, metrics, finite) = jax.lax.scan(
            lambda r, index: when(index < num_blocks, lambda r: self.block(agent, r, learn), r), runner,
            jnp.arange(max_blocks))
        episodes = jax.tree.map(lambda x: x.reshape(-1), episodes)
        if agent.diagnose is not None:  # once per learning chunk, on its own env steps; reads, never changes
            def diagnose(runner):
                return runner, agent.diagnose(runner.agent, runner.buffer, jax.random.fold_in(runner.key, DIAGNOSE_KEY),
                                              num_blocks * self.steps_per_block)

            _, diagnostics = when(learn, diagnose, runner)
            metrics.update({k: jnp.broadcast_to(v, (max_blocks,)) for k, v in diagnostics.items()})
        # Never save a chunk whose final state is bad, even if its last loss was still finite.
        last = num_blocks - 1
        finite = finite.at[last].set(finite[last] & all_finite(runner.agent))
        return runner, episodes, metrics, finite

    def eval_keys(self, eval_key, step):
        """The keys of the `eval_episodes` greedy episodes of the evaluation at env step `step`."""
        return jax.random.split(jax.random.fold_in(eval_key, step), self.eval_episodes)

    def evaluate_seed(self, agent_state, eval_key, step, hp):
        """`eval_episodes` greedy episodes: their returns."""
        agent = self.agent_of(hp)

        def episode(key):
            return greedy_episode(self.env, self.env_params, lambda obs, k: agent.act(agent_state, obs, k, False),
                                  key)[0]

        # One episode after the other: vmap would re-batch every loop of the env (MJX's are many) each
        # time the program is traced, seconds of every run's start-up, and on CPU it does not run faster.
        return jax.lax.map(episode, self.eval_keys(eval_key, step))

    def record_seed(self, agent_state, eval_key, step, hp):
        """The first greedy episode of the evaluation at `step`, recorded (`greedy_episode`'s record): a video's."""
        agent = self.agent_of(hp)
        return greedy_episode(self.env, self.env_params, lambda obs, k: agent.act(agent_state, obs, k, False),
                              self.eval_keys(eval_key, step)[0], record=True)


def steps_per_block(algo_cfg) -> int:
    """Env steps of one block of a complete algo config: `plan_every` if its agent plans, else `train_every`
    (the one owner of the block's length: the loop's programs and its schedule, `possjax.train.Schedule`)."""
    return agents.plan_every(algo_cfg) or algo_cfg.train_every


def greedy_episode(env, env_params, act: Callable, key, record: bool = False):
    """One greedy episode from `key` as evaluation plays it, `act(obs, key) -> action`: its (return, length).

    With `record`, also the env state before every step and whether the episode was still running then: the
    frames of a video are `states[running]`. The episode is cut at `MAX_EVAL_STEPS`.
    """
    k_reset, key = jax.random.split(key)
    obs, env_state = env.reset(k_reset, env_params)

    def body(carry, _):
        obs, env_state, key, total, length, running = carry
        key, k_act, k_env = jax.random.split(key, 3)
        action = act(obs, k_act)
        next_obs, next_state, reward, terminated, truncated, _ = env.step(k_env, env_state, action, env_params)
        total = total + jnp.where(running, reward, 0.0)
        length = length + running.astype(jnp.int32)
        carry = (next_obs, next_state, key, total, length, running & ~(terminated | truncated))
        return carry, (env_state, running) if record else None

    carry = (obs, env_state, key, jnp.float32(0), jnp.int32(0), jnp.bool_(True))
    carry, recorded = jax.lax.scan(body, carry, None, length=min(env.spec.max_episode_steps, MAX_EVAL_STEPS))
    return (carry[3], carry[4], *recorded) if record else (carry[3], carry[4])


def per_lane(fn: Callable, in_specs: tuple, lanes: int, mesh: Mesh, compiler_options) -> Callable:
    """`fn` of one lane, vmapped over the lanes and sharded across the mesh's devices (on CPU one lane each)."""
    lane_axes = tuple(None if s == P() else 0 for s in in_specs)
    if lanes == mesh.size:  # one lane per device (always on CPU): the lane axis of each shard has size 1
        # Index it away rather than vmap over it: the same program, but vmap's batching of every nested
        # loop (MJX's many, over and over to a fixed point) took most of a cached run's start-up.
        def on_device(*args):
            out = fn(*(a if axis is None else jax.tree.map(lambda x: x[0], a) for a, axis in zip(args, lane_axes)))
            return jax.tree.map(lambda x: jnp.asarray(x)[None], out)
    else:
        on_device = jax.vmap(fn, in_axes=lane_axes)
    return jax.jit(jax.shard_map(on_device, mesh=mesh, in_specs=in_specs, out_specs=P("seed"), check_vma=False),
                   compiler_options=compiler_options)


class Programs:
    """The programs of one config on `lanes` lanes: `init` (keys[lanes], hp) -> Runner; `chunk(max_blocks)`
    (Runner, hp, learn, num_blocks) -> (Runner, episodes, metrics, finite); `evaluate` (agent_state, eval_key,
    step, hp) -> returns[lanes, eval_episodes]; `record` (one lane's agent_state, eval_key, step, hp) -> its first
    evaluation episode recorded (`greedy_episode`). Every traced function takes the lanes' hyperparameter inputs `hp`
    (`possjax.sweep.inputs`, a leading lane axis). Jitted when built; `compiled` compiles each once."""

    def __init__(self, cfg: DictConfig, lanes: int):
        self.loop = Loop.of(cfg)
        self.env = self.loop.env
        self._lanes, self._mesh = lanes, seed_mesh(lanes)
        self.init = self._per_lane(self.loop.init_seed, (P("seed"), P("seed")))
        self.evaluate = self._per_lane(self.loop.evaluate_seed, (P("seed"), P("seed"), P(), P("seed")))
        self.record = jax.jit(self.loop.record_seed, compiler_options=self.env.xla_options)  # one lane: a video's
        self._chunks: dict[int, Callable] = {}
        self._compiled: dict[tuple, Any] = {}

    def _per_lane(self, fn, in_specs):
        return per_lane(fn, in_specs, self._lanes, self._mesh, self.env.xla_options)

    def chunk(self, max_blocks: int) -> Callable:
        if max_blocks not in self._chunks:
            self._chunks[max_blocks] = self._per_lane(functools.partial(self.loop.chunk_seed, max_blocks=max_blocks),
                                                      (P("seed"), P("seed"), P(), P()))
        return self._chunks[max_blocks]

    def compiled_names(self) -> list[tuple]:
        return list(self._compiled)

    def compiled(self, name: tuple, lower: Callable) -> tuple[Any, float]:
        """The program `name`, compiled from `lower()` the first time; and the seconds this call spent compiling."""
        if name in self._compiled:
            return self._compiled[name], 0.0
        begin = time.perf_counter()
        self._compiled[name] = lower().compile()
        return self._compiled[name], time.perf_counter() - begin


def program_key(cfg: DictConfig, lanes: int) -> str:
    """What the compiled programs depend on: not the numeric hyperparameters' values (they are inputs)."""
    keep = {k: OmegaConf.to_container(cfg[k], resolve=True) for k in ("env", "algo")}
    keep["algo"] = sweep.program_part(keep["algo"])
    keep.update(lanes=lanes, eval_episodes=cfg.eval_episodes, env_registrations=envs.registrations(cfg.env.name))
    return json.dumps(keep, sort_keys=True)


class ProgramCache:
    """Programs by `program_key`, the `size` most recently used kept: every run of a config that differs only in
    numeric values (tests, sweeps, resumes in one process) reuses one compile."""

    def __init__(self, size: int = 16):
        self.size = size
        self._entries: OrderedDict[str, Programs] = OrderedDict()

    def get(self, cfg: DictConfig, lanes: int) -> Programs:
        key = program_key(cfg, lanes)
        if key not in self._entries:
            self._entries[key] = self.build(cfg, lanes)
        self._entries.move_to_end(key)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)
        return self._entries[key]

    def build(self, cfg: DictConfig, lanes: int) -> Programs:
        return Programs(cfg, lanes)


PROGRAMS = ProgramCache()  # the process's cache: every train and train_sweep call uses it
