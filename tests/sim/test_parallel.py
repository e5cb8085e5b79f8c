"""Parallel rollouts in forked workers equal serial rollouts bit for bit."""

import numpy as np
import pytest
import torch

from torchpromp.sim import PandaThrowEnv, rollout_many
from torchpromp.sim.panda.env import start_trajectory
from torchpromp.sim.panda.oracle import throw_trajectory

pytestmark = pytest.mark.sim


def test_parallel_equals_serial_bit_for_bit():
    trajs = np.stack([throw_trajectory(0.1 * i - 0.2, 0.4 + 0.1 * i) for i in range(4)])
    env = PandaThrowEnv()
    serial = torch.stack([env.rollout(t) for t in trajs])
    parallel = rollout_many(trajs, n_workers=2)
    assert parallel.shape == (4, 639, 10) and parallel.dtype == torch.float64
    assert torch.equal(parallel, serial)
    assert torch.equal(rollout_many(torch.from_numpy(trajs), n_workers=1), serial)


def test_bad_inputs():
    with pytest.raises(ValueError, match="joint_trajs.*shape"):
        rollout_many(np.zeros((639, 7)))
    with pytest.raises(ValueError, match="n_workers"):
        rollout_many(np.stack([start_trajectory()] * 2), n_workers=0)


def test_a_dead_worker_is_replaced():
    import os
    import signal

    from torchpromp.sim import parallel

    trajs = np.stack([start_trajectory()] * 3)
    reference = rollout_many(trajs, n_workers=2)
    victim = next(iter(parallel._POOLS[2]._processes))
    os.kill(victim, signal.SIGKILL)
    assert torch.equal(rollout_many(trajs, n_workers=2), reference)
