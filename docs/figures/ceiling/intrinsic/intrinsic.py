"""The robot's own trials on held-out goals: 5 iterations of random demonstrations, Alg 2
(intrinsic) and Alg 3 (active choice) from the same N0 random demonstrations, held-out cost at 0
and 5; TASK is ``arm`` (the two-link arm) or ``xarm`` (the xArm reach, 16 held-out goals).

OMP_NUM_THREADS=1 python docs/figures/ceiling/intrinsic/intrinsic.py TASK SEED REPS N0
"""

import json
import sys
import time

import torch

from torchpromp.active import learn, make_modality
from torchpromp.experiments.ceiling import arm_task, xarm_heldout_task
from torchpromp.experiments.task_runs import initial_demonstrations

torch.set_num_threads(1)
task_name = sys.argv[1]
task = {"arm": arm_task, "xarm": xarm_heldout_task}[task_name]()
seed, reps, n_init = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
rows = []
t0 = time.perf_counter()
for rep in range(reps):
    demos = initial_demonstrations(task, n_init, seed, rep)
    for name, strategy, mods in (
        ("random_demos", "imitation", {"imitation": make_modality("imitation", task, "random")}),
        ("alg2_im", "intrinsic", None),
        ("alg3_active", "active", None),
    ):
        res = learn(
            task, demos, strategy, 5, seed + rep, n_basis=10, modalities=mods, evaluate_at=[5]
        )
        recs = res.records
        rows.append(
            {
                "rep": rep,
                "strategy": name,
                "cost0": recs[0]["task_cost"],
                "cost5": recs[-1]["task_cost"],
                "modalities": [r.get("modality") for r in recs[1:]],
            }
        )
    print(rep, time.perf_counter() - t0, flush=True)
json.dump(
    rows, open(f"docs/figures/ceiling/intrinsic/{task_name}_init{n_init}_seed{seed}.json", "w"), indent=1
)
