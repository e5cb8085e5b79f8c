"""Simulator benchmark: a 25-rollout task cost serial vs 2 worker processes, rollout and world
costs, database generation time and the oracle's landing-error distribution.

The reference for the speed ratio is the serial task cost measured in the same run.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
from _common import best_time, markdown_table, write_result
from threadpoolctl import threadpool_limits

from torchpromp.sim import PandaThrowEnv, generate_database, goal_grid, load_database, task_cost
from torchpromp.sim.panda.oracle import DatabaseOracle


def main() -> None:
    load = os.getloadavg()[0]
    torch.set_num_threads(1)
    with threadpool_limits(1):
        db = load_database("full")
        oracle = DatabaseOracle(db)

        def policy(goals: torch.Tensor) -> torch.Tensor:  # nearest demo's commands: no model cost
            return db.commands[[oracle.nearest(g) for g in goals]]

        env = PandaThrowEnv()
        build = best_time(lambda: PandaThrowEnv().close(), repeat=3)
        rollout = best_time(lambda: env.rollout(db.commands[0]), repeat=5)
        start = time.perf_counter()
        task_cost(policy, grid=5, n_workers=2)  # forks the pool
        cold = time.perf_counter() - start
        serial, parallel = float("inf"), float("inf")
        for _ in range(5):  # interleaved, best of 5: the shared machine's load drifts
            serial = min(serial, best_time(lambda: task_cost(policy, grid=5, env=env), repeat=1))
            parallel = min(
                parallel, best_time(lambda: task_cost(policy, grid=5, n_workers=2), repeat=1)
            )
        start = time.perf_counter()
        small = generate_database(10, 10, seed=123, n_workers=2, progress=False)
        generation = time.perf_counter() - start
        interior = task_cost(policy, grid=5, interior=True, n_workers=2).mean
        edge = task_cost(policy, grid=5, n_workers=2).mean

    speed = markdown_table(
        ["measurement", "wall time (s)", "ratio to serial"],
        [
            ["25-rollout task cost, serial (reference)", serial, 1.0],
            ["25-rollout task cost, 2 workers (pool warm)", parallel, serial / parallel],
            ["25-rollout task cost, 2 workers (incl. forking the pool)", cold, serial / cold],
            ["one 639-step rollout", rollout, ""],
            ["building a world (client + URDFs)", build, ""],
            ["generate_database(10 place, 10 throw), 2 workers", generation, ""],
            [
                (
                    f"generating the full database ({len(db)} demos, recorded at generation, "
                    f"{db.meta.get('n_workers')} workers)"
                ),
                float(db.meta.get("generation_seconds", float("nan"))),
                "",
            ],
        ],
    )
    rows = []
    for kind in ("place", "throw"):
        errors = db.errors[torch.from_numpy(db.kinds == kind)].numpy() * 1000
        rows.append(
            [
                kind,
                int(errors.size),
                float(np.median(errors)),
                float(np.percentile(errors, 95)),
                float(errors.max()),
            ]
        )
    small_errors = small.errors.numpy() * 1000
    rows.append(
        [
            "both (fresh 10 + 10, this run)",
            int(small_errors.size),
            float(np.median(small_errors)),
            float(np.percentile(small_errors, 95)),
            float(small_errors.max()),
        ]
    )
    landing = markdown_table(
        ["kind", "demos", "median (mm)", "95th percentile (mm)", "max (mm)"], rows
    )
    body = (
        f"Machine load average (1 min) at the start: {load:.1f} on {os.cpu_count()} cores "
        f"(the 2-worker speed-up needs a free core).\n\n{speed}\n\n"
        "Oracle landing error on the full database (final can xy vs requested goal):\n\n"
        f"{landing}\n\nPolicy used for the timings: replay the full-database demo nearest to each goal "
        f"(no model cost). Its task cost, i.e. how far the {len(goal_grid(5))} grid goals lie from the "
        f"nearest demo: {edge * 100:.1f} cm on the 5x5 grid, {interior * 100:.1f} cm on the interior grid."
    )
    write_result("sim_task_cost", "Simulator: task cost, rollouts, database", body)


if __name__ == "__main__":
    main()
