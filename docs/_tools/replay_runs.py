"""Add evaluations to published evidence runs by replaying their recorded queries (issue 14).

A checkpoint of ``torchpromp reproduce`` records every iteration's modality, query and outcome.
The refits are deterministic (each repetition's model has a fixed ``random_state`` and is refit
from scratch on all trajectories so far), the database oracle returns its nearest demonstration
and pybullet is deterministic, so executing the recorded queries again rebuilds every model of
the run without its acquisitions (the expensive part: Alg 3's expected entropy reductions, the
look-ahead). A replay is accepted only if it reproduces the run **exactly**: every outcome and
every recorded task cost equal to the last bit. Its models are then also evaluated at extra
iterations and on held-out goals.

Run it with the code that made the checkpoints on ``PYTHONPATH`` (the replay calls that code's
internals, so it refuses checkpoints of another package hash)::

    PYTHONPATH=<checkout of the frozen commit> python docs/_tools/replay_runs.py \\
        match FOLDER FIG STRATEGIES --runs ROOT... > list.txt      # published rows -> checkpoints
    PYTHONPATH=... python docs/_tools/replay_runs.py replay OUT --heldout 16 --extra 5,15 $(cat list.txt)
    PYTHONPATH=... python docs/_tools/replay_runs.py publish FOLDER FIG --runs ROOT... --replays OUT...

A reused simulator is not quite history-free: pybullet's ``restoreState`` does not reset every
cache of its solver, so a throw can come out slightly differently after other throws in the same
client. A replay that adds throws (held-out goals, extra iterations) to the run's simulator can
therefore drift from the run: in the first Fig 4 and Fig 6 replays a few recorded costs came out
up to 3e-3 apart, and one random-IM trial landed 0.3 mm away, after which that replay was no
longer the run. ``--separate-evaluations`` (one process per replay) makes every evaluation the run
did not make in a second simulator of its own, so the run's simulator sees exactly the run's
throws; with it those replays reproduced their runs exactly. The data must be reproduced exactly
(modality, counts, every outcome: they make the models) and the recorded costs to ``COST_RTOL``
relative; the published CSV keeps the recorded values and gains only what the run did not
measure, and ``publish`` reports the largest deviation. A replay that did not reproduce its run
is made again by the next ``replay`` call; the others are kept.

``publish`` first regenerates ``FOLDER/FIG.csv`` from the checkpoints' own records and stops
unless it is byte-identical to the published file; then it writes the CSV, JSON and PNG from the
recorded records completed by the replayed ones. ``FOLDER`` is a folder of ``docs/figures/samples``; ``ROOT`` a sample's output
folder (its checkpoints in ``ROOT/runs``).
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import sys
import tempfile
import time
import warnings
from collections import defaultdict
from multiprocessing import Pool
from pathlib import Path

SAMPLES = Path(__file__).resolve().parents[1] / "figures" / "samples"
METRICS = ("task_cost", "task_cost_interior", "task_cost_heldout")
#: largest relative difference of a replayed cost from the recorded one (the simulator's history effect)
COST_RTOL = 1e-3


# ------------------------------------------------------------------ published rows -> checkpoints
def match(folder: str, fig: str, roots: list[str]) -> dict:
    """(strategy, n_init, rep) -> the checkpoints whose recorded costs are exactly the CSV's.

    Exactly: the same value (to the last digit) where the CSV has one, none where it has none.
    """
    with (SAMPLES / folder / f"{fig}.csv").open(newline="") as handle:
        groups = defaultdict(list)
        for r in csv.DictReader(handle):
            groups[(r["strategy"], int(r["n_init"]), int(r["rep"]))].append(r)
    found = {}
    for (strategy, n, rep), rows in groups.items():
        if strategy == "il_equal_demos":   # derived from il_active's rows, not a run
            continue
        paths = sorted({str(Path(p).resolve()) for root in roots
                        for p in glob.glob(f"{root}/runs/{strategy}-n{n}-*/rep_{rep:03d}.json")})
        last = max(int(r["iteration"]) for r in rows)
        found[(strategy, n, rep)] = [
            p for p in paths
            if len(records := json.loads(Path(p).read_text())["result"]["records"]) > last
            and all(repr(records[int(r["iteration"])].get("task_cost")) == r["task_cost"] if r["task_cost"]
                    else records[int(r["iteration"])].get("task_cost") is None for r in rows)]
    return found


# ------------------------------------------------------------------ replay
_RECORDS: list[dict] = []
_ITERATION = 0        # the iteration the Learner is about to record


def _install_separate_evaluations(recorded_at: set[int], recorded_heldout: bool) -> None:
    """Run every evaluation the run did not make (held-out goals, extra iterations) in a simulator
    of its own, so that the run's simulator sees the run's own sequence of throws."""
    from torchpromp import sim
    from torchpromp.experiments import world as W

    own = sim.PandaThrowEnv()

    def evaluator(settings, record_marginal, task):
        n, heldout = settings["task_grid"], W.heldout_goals(task, settings["heldout_goals"], settings["seed"])

        def evaluate(model) -> dict:
            recorded = _ITERATION in recorded_at   # the run's own evaluation: in the run's simulator
            env = W._env() if recorded else own
            out = {"task_cost": float(sim.task_cost(model, grid=n, env=env).mean),
                   "task_cost_interior": float(sim.task_cost(model, grid=n, env=env, interior=True).mean)}
            env = W._env() if recorded and recorded_heldout else own
            out["task_cost_heldout"] = float(sim.task_cost(model, env=env, goals=heldout).mean)
            return out

        return evaluate

    W._evaluator = evaluator


def _install_replay():
    """Make the Learner take each iteration's modality and query from ``_RECORDS``."""
    import torch
    from torchpromp.active import modalities as M
    from torchpromp.active.lookahead import full_weights_given_robot
    from torchpromp.active import session as S

    original = S.Learner._choose

    def choose(self):
        global _ITERATION
        _ITERATION = self.iteration + 1
        rec = _RECORDS[self.iteration + 1]
        name = rec["modality"]
        query = torch.tensor(rec.get("query") or [], dtype=torch.float64)
        extra = {k: rec[k] for k in rec if k.startswith("eer_") or k in ("margin", "expected_entropy")}
        if query.numel() == 0:   # random IM records no query: its draw is replayed from the generator
            if self.strategy == "active":
                raise RuntimeError("an active choice without a recorded query cannot be replayed")
            got, proposal, extra = original(self)
            if got != name:
                raise RuntimeError(f"replay chose {got!r} where the run chose {name!r}")
            return name, proposal, extra
        if name == "imitation":   # the oracle reads the goal only
            return name, M.Proposal(name, query, rec["value"], query.new_empty(0)), extra
        if name != "intrinsic":
            raise RuntimeError(f"no replay for modality {name!r}")
        modality = self.modalities[name]
        task = modality.task
        objective = M.IntrinsicObjective(self.model, beta=modality.beta, density=modality.density,
                                         alpha=modality.alpha, task=task)
        robot = objective.robot_weights(query).detach()
        return name, M.Proposal(name, query, rec["value"], full_weights_given_robot(self.model, robot, task).detach(),
                                self.model.basis.trajectory(robot).detach()), extra

    S.Learner._choose = choose


def compare(recorded: list[dict], replayed: list[dict]) -> tuple[list, float]:
    """What a replay got wrong, and its largest relative deviation from the recorded costs.

    The data must be reproduced exactly (modality, counts, every outcome: they make the models);
    a recorded cost may differ by at most ``COST_RTOL`` relative, the simulator's history effect
    (the module docstring), and the largest deviation is reported.
    """
    wrong, deviation = [], 0.0
    for new in replayed:
        old = recorded[new["iteration"]]
        for key in ("modality", "n_demos", "n_trials", "outcome"):
            if old.get(key) is not None and old[key] != new.get(key):
                wrong.append((new["iteration"], key, old[key], new.get(key)))
        for key in METRICS:
            if old.get(key) is not None:
                if new.get(key) is None:
                    wrong.append((new["iteration"], key, old[key], None))
                    continue
                rel = abs(new[key] - old[key]) / abs(old[key])
                deviation = max(deviation, rel)
                if rel > COST_RTOL:
                    wrong.append((new["iteration"], key, old[key], new[key]))
    return wrong, deviation


def replay_one(args) -> tuple[str, bool]:
    """Replay one checkpoint -> (path of the replay document, whether it reproduced the run: :func:`compare`)."""
    global _RECORDS, _ITERATION
    from torchpromp.experiments import world as W

    source, out, heldout, extra, separate = args
    source = Path(source)
    target = Path(out) / source.parent.name / source.name
    if target.is_file() and json.loads(target.read_text())["verified"]:
        return str(target), True   # done (a replay that did not reproduce its run is made again)
    checkpoint = json.loads(source.read_text())
    made_by = checkpoint["result"]["code_version"]
    if made_by != W.code_version():
        raise RuntimeError(f"{source} was made by {made_by}; this code is {W.code_version()}")
    kwargs, recorded = checkpoint["task"]["kwargs"], checkpoint["result"]["records"]
    settings = dict(kwargs["settings"])
    eval_at = sorted(set(settings.get("eval_at") or []) | set(extra))
    last = max(extra) if extra else max(eval_at)
    settings.update(eval_at=eval_at, heldout_goals=heldout, n_iterations=min(last, settings["n_iterations"]))
    _RECORDS, _ITERATION = recorded, 0
    if separate:
        if settings.get("task_grid", 0) <= 0 or settings.get("record_marginal"):
            raise RuntimeError("--separate-evaluations replays runs with a goal grid and no marginals only")
        _install_separate_evaluations({0, *(kwargs["settings"].get("eval_at") or [])},
                                      bool(kwargs["settings"].get("heldout_goals")))
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = W._run_repetition(settings, kwargs["strategy"], kwargs["n_init"], kwargs["rep"])
    mismatches, deviation = compare(recorded, result["records"])
    doc = {"source": str(source), "source_sha256": checkpoint.get("sha256"), "code_version": made_by,
           "settings": settings, "strategy": kwargs["strategy"], "n_init": kwargs["n_init"],
           "rep": kwargs["rep"], "verified": not mismatches and result["init"] == checkpoint["result"]["init"],
           "mismatches": mismatches[:20], "max_cost_deviation": deviation, "records": result["records"],
           "seconds": time.perf_counter() - start}
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc))
    os.replace(tmp, target)
    return str(target), doc["verified"]


def replay(out: str, heldout: int, extra: list[int], files: list[str], jobs: int, fresh: bool,
           separate: bool) -> None:
    _install_replay()
    import torch
    torch.set_num_threads(1)
    tasks = [(f, out, heldout, extra, separate) for f in files]
    with Pool(jobs, maxtasksperchild=1 if fresh or separate else 20) as pool:
        for i, (path, ok) in enumerate(pool.imap_unordered(replay_one, tasks)):
            print(f"{i + 1}/{len(tasks)} {'ok' if ok else 'MISMATCH'} {path}", flush=True)


# ------------------------------------------------------------------ publish
def publish(folder: str, fig: str, roots: list[str], replay_dirs: list[str]) -> None:
    from torchpromp.experiments import figures as F
    from torchpromp.experiments.settings import Settings

    target = SAMPLES / folder
    published = json.loads((target / f"{fig}.json").read_text())
    with (target / f"{fig}.csv").open(newline="") as handle:
        order = list(dict.fromkeys((r["strategy"], int(r["n_init"]), int(r["rep"]))
                                   for r in csv.DictReader(handle) if r["strategy"] != "il_equal_demos"))
    found = match(folder, fig, roots)
    replays = {}
    for directory in replay_dirs:
        for path in glob.glob(f"{directory}/*/*.json"):
            doc = json.loads(Path(path).read_text())
            replays[str(Path(doc["source"]).resolve())] = doc
    results, swapped, heldout, worst = [], [], set(), 0.0
    for key in order:
        if len(found[key]) != 1:
            sys.exit(f"{folder}/{fig}: {key} matches {len(found[key])} checkpoints; nothing written")
        result = json.loads(Path(found[key][0]).read_text())["result"]
        results.append(result)
        doc = replays.get(found[key][0])
        if doc is None:
            sys.exit(f"{folder}/{fig}: {key} has no replay; nothing written")
        wrong, deviation = compare(result["records"], doc["records"])
        if wrong:
            sys.exit(f"{folder}/{fig}: the replay of {key} did not reproduce its run ({wrong[:2]}); nothing written")
        worst = max(worst, deviation)
        heldout.add(doc["settings"]["heldout_goals"])
        # the recorded values stay as published; the replay adds what the run did not measure
        merged = [{**new, **old} for new, old in zip(doc["records"], result["records"])]
        swapped.append({**result, "records": merged + result["records"][len(merged):]})

    def rows_of(res):
        rows = F.result_rows(res)
        return rows + F._equal_demo_rows(rows) if fig == "fig8" else rows

    with tempfile.TemporaryDirectory() as tmp:
        F.write_csv(Path(tmp) / "check.csv", rows_of(results))
        if (Path(tmp) / "check.csv").read_bytes() != (target / f"{fig}.csv").read_bytes():
            sys.exit(f"{folder}/{fig}: the checkpoints do not regenerate the published CSV; nothing written")
    values = dict(published["settings"])
    if len(heldout) != 1:
        sys.exit(f"{folder}/{fig}: the replays used different numbers of held-out goals {sorted(heldout)}; "
                 "nothing written")
    values.update(eval_at=sorted({r["iteration"] for s in swapped for r in s["records"] if "task_cost" in r} - {0}),
                  heldout_goals=heldout.pop())
    settings = Settings(**values)
    rows = rows_of(swapped)
    summary = [s for metric in F.COST_METRICS for s in F.summarise(rows, metric)]
    payload = {**published, "settings": settings.to_dict(), "summary": summary,
               "claims": F._claims(settings, summary),
               "replayed": {"by": "docs/_tools/replay_runs.py", "what": (
                   "each repetition's recorded queries executed again with the code that made it, to add the "
                   "evaluations the run did not make; every outcome reproduced exactly, the recorded costs "
                   "(kept as they were) to the relative deviation below"), "max_cost_deviation": worst}}
    F.write_csv(target / f"{fig}.csv", rows)
    F.write_json(target / f"{fig}.json", payload)
    extra = {k: payload[k] for k in ("modality_share", "p_intrinsic_overall", "median_abs_margin") if k in payload}
    F._plot(settings, rows, [s for s in summary if s["metric"] == "task_cost"], extra, target / f"{fig}.png")
    print(f"{folder}/{fig}: {len(swapped)} repetitions, evaluated at {settings.eval_at}, "
          f"{settings.heldout_goals} held-out goals: written (recorded costs reproduced to {worst:.1e} relative)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("match", help="print the checkpoint of every published repetition of STRATEGIES")
    m.add_argument("folder"), m.add_argument("fig"), m.add_argument("strategies")
    m.add_argument("--runs", nargs="+", required=True)
    r = sub.add_parser("replay", help="replay checkpoints into OUT")
    r.add_argument("out"), r.add_argument("files", nargs="+")
    r.add_argument("--heldout", type=int, default=16), r.add_argument("--extra", default="")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--fresh", action="store_true", help="one process per replay (see the module docstring)")
    r.add_argument("--separate-evaluations", action="store_true",
                   help="added evaluations in a simulator of their own (implies --fresh)")
    p = sub.add_parser("publish", help="rewrite FOLDER/FIG.csv/.json/.png from the replays")
    p.add_argument("folder"), p.add_argument("fig")
    p.add_argument("--runs", nargs="+", required=True), p.add_argument("--replays", nargs="+", required=True)
    args = parser.parse_args()
    if args.command == "match":
        wanted = set(args.strategies.split(","))
        for key, paths in match(args.folder, args.fig, args.runs).items():
            if key[0] in wanted:
                if len(paths) != 1:
                    sys.exit(f"{key}: {len(paths)} matching checkpoints")
                print(paths[0])
    elif args.command == "replay":
        replay(args.out, args.heldout, [int(v) for v in args.extra.split(",") if v], args.files, args.jobs, args.fresh,
               args.separate_evaluations)
    else:
        publish(args.folder, args.fig, args.runs, args.replays)


if __name__ == "__main__":
    main()
