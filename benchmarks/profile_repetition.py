"""Benchmark 6: where the time of a full-size repetition goes (profile of the experiment runner).

Profiles, with :mod:`cProfile`, one Fig 4 repetition (Alg 1 from 2 demonstrations, the full
database, 20 iterations, the task cost measured at every iteration on the 5 × 5 and the interior
grid, as in the paper) and a few iterations of Alg 3 (Fig 8's active choice), and splits the wall
time into the simulator's rollouts, the MAP policy (conditioning + mode for every evaluation
goal), the model refits, the acquisitions (each modality's ``propose``) and Alg 3's arbitration
(expected entropy reductions), by the cumulative time of those functions.

Run: ``python benchmarks/profile_repetition.py [--alg3-iterations 3]``.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

from _common import markdown_table, write_result

#: part -> (file suffix, function name) whose cumulative time is that part
PARTS = {
    "simulator rollouts": [("sim/panda/env.py", "rollout")],
    "MAP policy (task-cost goals)": [("promp.py", "goal_policy")],
    "model refits": [("promp.py", "fit")],
    "acquisitions (propose)": [("active/modalities.py", "propose")],
    "Alg 3 arbitration (EERs)": [("active/modalities.py", "choose_modality")],
}


def _split(stats: pstats.Stats) -> dict[str, float]:
    """Cumulative seconds of each part (the outermost call's: recursion is not double-counted)."""
    out = {}
    for part, targets in PARTS.items():
        total = 0.0
        for (filename, _, name), (_, _, _, cumtime, _) in stats.stats.items():
            if any(filename.endswith(suffix) and name == fn for suffix, fn in targets):
                total += cumtime
        out[part] = total
    return out


def profile(settings: dict, strategy: str, n_init: int) -> tuple[float, dict[str, float]]:
    from torchpromp.experiments.world import run_repetition

    profiler = cProfile.Profile()
    start = time.perf_counter()
    profiler.enable()
    run_repetition(settings, strategy, n_init, 0)
    profiler.disable()
    wall = time.perf_counter() - start
    return wall, _split(pstats.Stats(profiler))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alg3-iterations", type=int, default=3)
    args = parser.parse_args()
    import torch
    from threadpoolctl import threadpool_limits

    from torchpromp.experiments.settings import settings_for

    torch.set_num_threads(1)
    runs = [
        (
            "Fig 4 repetition (Alg 1, 20 iterations, cost every iteration)",
            settings_for("fig4").to_dict(),
            "il_active",
            2,
        ),
        (
            f"Alg 3 (Fig 8 active choice), {args.alg3_iterations} iterations, cost every iteration",
            settings_for("fig8", n_iterations=args.alg3_iterations).to_dict(),
            "choice",
            2,
        ),
    ]
    rows = []
    with threadpool_limits(1):
        for title, settings, strategy, n_init in runs:
            wall, parts = profile(settings, strategy, n_init)
            rows.append([title, f"{wall:.1f}", *(f"{100 * parts[p] / wall:.0f} %" for p in PARTS)])
    load = os.getloadavg()[0]
    body = (
        markdown_table(["run", "wall (s)", *PARTS], rows)
        + f"\n\nOne thread; 1-minute load average at the end {load:.1f}. Shares are cumulative times of "
        "the named functions; Alg 3's arbitration contains its two acquisitions (`propose`), so "
        "in the Alg 3 row those two columns overlap. Whatever is left is the data handling of "
        "the loop and the start-up (database load, simulator start)."
    )
    write_result("profile_repetition", "Where a repetition's time goes (benchmark 6)", body)


if __name__ == "__main__":
    main()
