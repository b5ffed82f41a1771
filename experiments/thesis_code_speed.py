"""Env-steps/s of the thesis's own PyTorch code (github.com/tejaey/RL_possibility_theory, src/), one seed.

    VENV/bin/python experiments/thesis_code_speed.py --code CHECKOUT [--steps N] [AGENT:ENV ...]

VENV: a venv with `pip install torch==2.13.0 "gymnasium[mujoco,box2d]" json_tricks matplotlib readchar tqdm`;
CHECKOUT: a checkout of the thesis's repository (its src/ is imported).

Runs in a venv with torch + gymnasium, never with possjax (it imports nothing of possjax, nothing imports it).
For each (figure, agent, env) of the slice it runs the thesis code's own training loop, `training_loop_qn` or
`training_loop_ac` (src/training_loop.py), learning updates included, with the code's own settings:

  pdqn, ensemble, ddpg, zerostep, onestep: the code's experiment functions (src/experiments.py) are called as
    run_exp_1/2/3.py call them; each loops over all its variants, and a stand-in for the training loop runs the
    one variant named below and returns at once for the others (before the clock starts).
  dqn: the code has no DQN experiment function; its parts (SimpleDQN, td_loss_single_dqn, single_dqn_eps_greedy)
    go through `training_loop_qn` with mean_var_experiment's loop settings, hidden 64 as run_exp_1 (lr 1e-3).

The clock starts at the agent's first action (after imports, network construction and the code's random
buffer prefill) and stops inside env.step after N further env steps (episodes run to their natural or
time-limit end; `episodes` is set past reach). Prints one row per run: steps timed, episodes begun, wall seconds,
env-steps/s, and the process's CPU seconds (user + system, all threads) with env-steps per CPU second: on a
shared machine the CPU figure moves less with other load than the wall-clock one. Torch's thread count is
its default (the core count) unless OMP_NUM_THREADS is set.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import platform
import random
import sys
import time

import gymnasium as gym
import numpy as np

# (figure, agent, env); the default slice
SLICE = [("7.1", "dqn", "CartPole-v1"), ("7.1", "pdqn", "CartPole-v1"),
         ("7.1", "dqn", "LunarLander-v3"), ("7.1", "pdqn", "LunarLander-v3"),
         ("7.2", "ensemble", "CartPole-v1"), ("7.2", "ensemble", "LunarLander-v3"),
         ("7.3", "ddpg", "Hopper-v5"), ("7.3", "zerostep", "Hopper-v5"), ("7.3", "onestep", "Hopper-v5"),
         ("7.3", "onestep", "Walker2d-v5")]
DISCRETE = {"dqn", "pdqn", "ensemble"}
WHAT = {"dqn": "training_loop_qn(SimpleDQN, td_loss_single_dqn, single_dqn_eps_greedy)",
        "pdqn": "mean_var_experiment: dkl_loss_maxexpected",
        "ensemble": "ensemble_experiment: td_ensemble_mle_max_update_minTrue_weighted_sum",
        "ddpg": "possibilistic_model_exp(method=onestep): mode null",
        "zerostep": "possibilistic_model_exp(method=zerostep): mode gaussian",
        "onestep": "possibilistic_model_exp(method=onestep): mode gaussian"}


class Stop(BaseException):
    """Raised from env.step when the slice is done; a BaseException, so the code's `except Exception` lets it by."""


class Clock:
    def __init__(self, steps: int):
        self.steps, self.start, self.seconds, self.n, self.episodes = steps, None, None, 0, 0
        self.cpu_start = self.cpu_seconds = None


class Counted(gym.Wrapper):
    def __init__(self, env, clock: Clock):
        super().__init__(env)
        self.clock = clock

    def reset(self, **kwargs):
        self.clock.episodes += self.clock.start is not None
        return self.env.reset(**kwargs)

    def step(self, action):
        out, c = self.env.step(action), self.clock
        if c.start is not None:
            c.n += 1
            if c.n == c.steps:
                c.seconds, c.cpu_seconds = time.perf_counter() - c.start, time.process_time() - c.cpu_start
                raise Stop
        return out


def timed(loop, clock: Clock, wanted):
    """A stand-in for `loop`: runs it, env counted and clock started at the first action, for the wanted variant."""
    def run(**kw):
        if not wanted(kw):
            return [0.0]
        key = "select_action" if "select_action" in kw else "select_action_func"
        act = kw[key]

        def select(**a):
            if clock.start is None:
                clock.start, clock.cpu_start = time.perf_counter(), time.process_time()
            return act(**a)
        kw[key], kw["env"] = select, Counted(kw["env"], clock)
        return loop(**kw)
    return run


def measure(agent: str, env_name: str, steps: int) -> Clock:
    import torch
    from torch import optim

    import action_selection as sel
    ex = importlib.import_module("experiments")  # the thesis code's src/experiments.py, not possjax's folder
    import loss_func
    import qnets
    import training_loop
    from utils import ReplayBuffer, hard_target_update

    random.seed(0), np.random.seed(0), torch.manual_seed(0)
    clock, far = Clock(steps), 10**9
    qn = lambda wanted: timed(training_loop.training_loop_qn, clock, wanted)  # noqa: E731
    mode = "null" if agent == "ddpg" else "gaussian"
    ex.training_loop_ac = timed(training_loop.training_loop_ac, clock,
                                lambda kw: kw["loss_func"].next_state_sample == mode)
    try:
        if agent == "pdqn":  # as run_exp_1.py
            ex.training_loop_qn = qn(lambda kw: isinstance(kw["select_action"], sel.mean_logvar_maxexpected))
            ex.mean_var_experiment(env_name, episodes=far, batch_size=256, hidden_dim=64, num_runs=1)
        elif agent == "ensemble":  # as run_exp_2.py
            ex.training_loop_qn = qn(lambda kw: kw["td_lossfunc"].possibility_update == "mle_max_update"
                                     and kw["td_lossfunc"].use_ensemble_min
                                     and isinstance(kw["select_action"], sel.ensemble_action_maximum_expected))
            ex.ensemble_experiment(env_name, episodes=far, num_ensemble=5, num_runs=1)
        elif agent in ("ddpg", "zerostep", "onestep"):  # as run_exp_3.py
            ex.possibilistic_model_exp(env_name, episodes=far, num_runs=1,
                                       method="zerostep" if agent == "zerostep" else "onestep")
        elif agent == "dqn":
            env = ex.make_env(env_name)
            s, a = env.observation_space.shape[0], env.action_space.n
            online, target = qnets.SimpleDQN(s, a, 64), qnets.SimpleDQN(s, a, 64)
            hard_target_update(online, target)
            qn(lambda kw: True)(
                env=env, online_qnet=online, target_qnet=target, optimizers=[optim.Adam(online.parameters(), lr=1e-3)],
                td_lossfunc=loss_func.td_loss_single_dqn(GAMMA=0.99), select_action=sel.single_dqn_eps_greedy(a),
                replay_buffer=ReplayBuffer(), print_info=True, discrete=True,
                configs={"action_dim": a, "state_dim": s, "episodes": far, "batch_size": 256, "gamma": 0.99,
                         "eps": 0.1, "tau_soft_update": 0.05, "update_steps": 3})
        raise RuntimeError(f"{agent} on {env_name}: the loop ended before {steps} steps")
    except Stop:
        return clock


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="*", metavar="AGENT:ENV", help="a subset of the slice (default: all of it)")
    p.add_argument("--code", required=True, help="a checkout of tejaey/RL_possibility_theory")
    p.add_argument("--steps", type=int, help="env steps timed per run (default 20000 discrete, 10000 continuous)")
    args = p.parse_args()
    sys.path.insert(0, os.path.join(args.code, "src"))
    import torch

    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}  {platform.node()}  nproc={os.cpu_count()}  {cpu}  "
          f"torch {torch.__version__} threads={torch.get_num_threads()}  gymnasium {gym.__version__}")
    runs = [r for r in SLICE if not args.runs or f"{r[1]}:{r[2]}" in args.runs]
    print(f"{'fig':<5}{'agent':<10}{'env':<16}{'steps':>7}{'episodes':>9}{'seconds':>9}{'env-steps/s':>13}"
          f"{'cpu s':>8}{'steps/cpu-s':>13}  thesis code")
    for fig, agent, env_name in runs:
        steps = args.steps or (20_000 if agent in DISCRETE else 10_000)
        with contextlib.redirect_stdout(sys.stderr):  # the thesis code's own prints
            c = measure(agent, env_name, steps)
        print(f"{fig:<5}{agent:<10}{env_name:<16}{c.n:>7}{c.episodes:>9}{c.seconds:>9.1f}{c.n / c.seconds:>13.1f}"
              f"{c.cpu_seconds:>8.1f}{c.n / c.cpu_seconds:>13.1f}  {WHAT[agent]}", flush=True)


if __name__ == "__main__":
    main()
