"""Fingerprints of every agent's training: `python -m experiments.digest [--only NAME ...] [--steps N]`.

Trains each agent briefly on a small config (2 seeds, tiny networks, checkpoints and evaluation off; the MuJoCo
agents on Hopper) and prints one SHA-256 per agent over its final training state (networks, optimiser moments,
possibility weights, replay buffer, env state, keys) and its logged metrics. Run it on two checkouts to check that
a refactor changed no bit of any agent: the same digests, line for line. A digest depends on the machine's
XLA CPU code (its instruction set), so compare digests made on the same machine.
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

SMALL = ["num_seeds=2", "checkpoint_every=0", "eval_every=0", "log_every=500", "algo.learning_starts=200",
         "algo.batch_size=32", "algo.buffer_size=2000"]
AGENTS = {  # name -> the overrides of its run
    "dqn": ["env=cartpole", "algo=dqn", "algo.hidden=32"],
    "pdqn mev": ["env=cartpole", "algo=pdqn", "algo.hidden=32"],
    "pdqn logvar": ["env=stochastic_cartpole", "algo=pdqn", "algo.hidden=32", "algo.action_selection=logvar"],
    "ensemble conservative bayes mev": ["env=cartpole", "algo=ensemble", "algo.hidden=32", "algo.size=3"],
    "ensemble independent ema vote": ["env=cartpole", "algo=ensemble", "algo.hidden=32", "algo.size=3",
                                      "algo.target=independent", "algo.possibility_update=ema",
                                      "algo.action_selection=vote"],
    "mv_ensemble": ["env=cartpole", "algo=mv_ensemble", "algo.hidden=32", "algo.size=3"],
    "atomic": ["env=two_state", "algo=atomic", "algo.learning_starts=1", "algo.batch_size=1"],
    "dqn lunar_lander": ["env=lunar_lander", "algo=dqn", "algo.hidden=32"],
    "ddpg": ["env=hopper", "algo=ddpg", "algo.hidden=32"],
    "zerostep gaussian": ["env=hopper", "algo=zerostep", "algo.hidden=32", "algo.state_model=gaussian"],
    "onestep quantile": ["env=hopper", "algo=onestep", "algo.hidden=32", "algo.state_model=quantile"],
}


def digest(result) -> str:
    """SHA-256 of every leaf of the final state and every logged column, in a fixed order."""
    import jax

    h = hashlib.sha256()
    for path, leaf in jax.tree_util.tree_leaves_with_path(result.state):
        h.update(jax.tree_util.keystr(path).encode())
        h.update(np.asarray(jax.random.key_data(leaf) if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)
                            else leaf).tobytes())
    for table in (result.episodes, result.updates):
        for name in sorted(table):
            h.update(name.encode())
            h.update(np.ascontiguousarray(table[name]).tobytes())
    return h.hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="*", choices=list(AGENTS), default=list(AGENTS))
    parser.add_argument("--steps", type=int, default=2000, help="env steps per seed (default 2000)")
    args = parser.parse_args()
    import jax

    import possjax

    for name in args.only:
        cfg = possjax.compose_config([*AGENTS[name], *SMALL, f"total_steps={args.steps}"])
        result = possjax.train(jax.random.PRNGKey(0), cfg, progress=False)
        print(f"{name:34s} {digest(result)}", flush=True)


if __name__ == "__main__":
    main()
