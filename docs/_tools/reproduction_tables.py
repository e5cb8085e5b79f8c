"""Print the markdown tables of ``docs/reproduction.md`` from the experiments' JSON files.

Usage: ``python docs/_tools/reproduction_tables.py RESULTS_DIR`` (the ``--out`` folder of
``torchpromp reproduce``). Task costs are printed in centimetres as mean ± standard error over the
repetitions, at the iterations where the task cost was measured.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def cost_table(path: Path, metric: str = "task_cost") -> str:
    data = json.loads(path.read_text())
    curves: dict = {}
    for s in data["summary"]:
        if s["metric"] == metric:
            curves.setdefault((s["strategy"], s["n_init"]), {})[s["iteration"]] = s
    iterations = sorted({it for curve in curves.values() for it in curve})
    lines = ["| strategy | initial demos | n | " + " | ".join(f"it {i}" for i in iterations) + " |",
             "|---|---|---|" + "---|" * len(iterations)]
    for (strategy, n_init), curve in sorted(curves.items()):
        n = max(s["n"] for s in curve.values())
        cells = [f"{100 * curve[i]['mean']:.1f} ± {100 * curve[i]['se']:.1f}" if i in curve else "—"
                 for i in iterations]
        lines.append(f"| {strategy} | {n_init} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    results = Path(sys.argv[1] if len(sys.argv) > 1 else "results")
    for path in sorted(results.glob("fig*.json")):
        data = json.loads(path.read_text())
        if "summary" not in data:  # fig1 / fig2 only plot the database
            continue
        s = data["settings"]
        print(f"### {path.stem}: {s['n_reps']} repetitions, {s['n_iterations']} iterations, "
              f"database {s['database']}, seed {s.get('seed', 0)}, "
              + (f"evaluated at 0, {', '.join(map(str, s['eval_at']))}" if s.get("eval_at")
                 else f"eval every {s.get('eval_every', 1)}")
              + f", code {data.get('code_versions')}\n")
        for metric in ("task_cost", "task_cost_interior", "task_cost_heldout"):
            if any(x["metric"] == metric for x in data["summary"]):
                print(f"{metric} (cm):\n\n{cost_table(path, metric)}\n")
        for key in ("p_intrinsic_overall", "modality_share", "joint_limit_warnings"):
            if key in data:
                print(f"{key}: {data[key]}\n")


if __name__ == "__main__":
    main()
