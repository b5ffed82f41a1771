"""Throughput of an env (registered, gymnax/<id>, brax/<name>, ...): jit(vmap) random-action rollouts via lax.scan.

    python -m experiments.bench_env lunar_lander --num-envs 256 3 --steps 1000 \
        --gymnasium LunarLander-v3

For each number of copies it prints the compile time and env-steps/s of a scan of
`--steps` steps (the compiled call is timed on its second run).  With `--gymnasium ID`
it also times one Gymnasium env with random actions in a Python loop.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

from possjax import envs


def _random_action(key, spec):
    if spec.discrete:
        return jax.random.randint(key, (), 0, spec.num_actions)
    low = jnp.asarray(spec.action_low, jnp.float32)
    high = jnp.asarray(spec.action_high, jnp.float32)
    return jax.random.uniform(key, low.shape, jnp.float32, low, high)


def make_rollout(env, params, num_envs: int, steps: int):
    spec = env.spec

    def one_env(key):
        k_reset, k_run = jax.random.split(key)
        _, state = env.reset(k_reset, params)

        def body(state, k):
            k_act, k_step = jax.random.split(k)
            _, state, reward, _, _, _ = env.step(k_step, state, _random_action(k_act, spec), params)
            return state, reward

        state, rewards = jax.lax.scan(body, state, jax.random.split(k_run, steps))
        return rewards.sum()

    return jax.jit(lambda key: jax.vmap(one_env)(jax.random.split(key, num_envs)), compiler_options=env.xla_options)


def bench_ours(name: str, num_envs: int, steps: int, seed: int = 0) -> dict:
    env, params = envs.make(name)
    rollout = make_rollout(env, params, num_envs, steps)
    t0 = time.perf_counter()
    jax.block_until_ready(rollout(jax.random.PRNGKey(seed)))  # compile + first run
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(rollout(jax.random.PRNGKey(seed + 1)))
    run_s = time.perf_counter() - t0
    return dict(num_envs=num_envs, compile_s=compile_s - run_s, steps_per_s=num_envs * steps / run_s)


def bench_gymnasium(env_id: str, seconds: float = 5.0, seed: int = 0) -> float:
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        n += 1
        if term or trunc:
            env.reset()
    rate = n / (time.perf_counter() - t0)
    env.close()
    return rate


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("env", help=f"registered env, one of: {', '.join(envs.names())}; or {envs.other_forms()}")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[256, 3],
                        help="numbers of vmapped copies, each timed in turn (default 256 3)")
    parser.add_argument("--steps", type=int, default=1000, help="scan length per rollout")
    parser.add_argument("--gymnasium", default=None, help="also time this Gymnasium env id (one env, Python loop)")
    parser.add_argument("--gym-seconds", type=float, default=5.0,
                        help="seconds the Gymnasium env is timed for, at the start and again at the end (default 5)")
    args = parser.parse_args(argv)

    print(f"env {args.env}, {args.steps} steps per rollout, backend {jax.default_backend()}")
    gym_rate = None
    if args.gymnasium:
        gym_rate = bench_gymnasium(args.gymnasium, args.gym_seconds)
        print(f"  gymnasium {args.gymnasium} (1 env, Python loop): {gym_rate:12,.0f} env-steps/s")
    for n in args.num_envs:
        r = bench_ours(args.env, n, args.steps)
        ratio = f"  ({r['steps_per_s'] / gym_rate:5.1f}x gymnasium)" if gym_rate else ""
        print(
            f"  ours num_envs={n:<6d} compile {r['compile_s']:6.1f} s   {r['steps_per_s']:12,.0f} env-steps/s{ratio}",
            flush=True,
        )
    if args.gymnasium:  # the machine is shared: time the reference again at the end
        gym_rate2 = bench_gymnasium(args.gymnasium, args.gym_seconds)
        print(f"  gymnasium {args.gymnasium} again at the end: {gym_rate2:12,.0f} env-steps/s")


if __name__ == "__main__":
    main()
