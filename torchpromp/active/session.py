"""The learning loop shared by every experiment: choose a modality, query, refit, evaluate.

:class:`Learner` runs it one iteration at a time (``step()``), so that an interactive front end
can drive it; :func:`learn` is the task-first entry point that builds everything from a
:class:`~torchpromp.Task` and runs a whole session (a :class:`Learner` with explicit modalities
and model factory runs any other: ``Learner(task, initial, modalities, make_model=...).run()``).

Examples
--------
>>> import torch, torchpromp as tp
>>> t = torch.linspace(0, 1, 20, dtype=torch.float64)[:, None]
>>> task = tp.Task(blocks={"robot": 2, "object": 2}, robot="robot", goal=("object", (0, 1)),
...                goal_bounds=torch.tensor([[-1.0, -1.0], [1.0, 1.0]]), n_steps=20,
...                demonstrate=lambda goal: torch.cat([t * goal, t * goal], -1))
>>> goals = torch.tensor([[-0.5, 0.2], [0.4, -0.3], [0.1, 0.8]], dtype=torch.float64)
>>> demos = torch.stack([task.run_demonstrate(g) for g in goals])    # (3, 20, 4)
>>> result = tp.active.learn(task, demos, strategy="imitation", n_iterations=2, n_basis=8,
...                          seed=0)
>>> result.records[-1]["modality"], result.trajectories.shape
('imitation', torch.Size([5, 20, 4]))
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any

import torch

from .._validation import check_int, check_iterations
from ..task import Task
from .modalities import MODALITIES, Modality, choose_modality, make_modality, session_task

__all__ = ["STRATEGIES", "Learner", "LearningResult", "learn", "task_modalities"]

#: Strategy names; any modality name also works and means "always that modality".
STRATEGIES = ("active", "random")


def _check_strategy(strategy: str, modalities: Mapping[str, Modality]) -> None:
    valid = STRATEGIES + tuple(modalities)
    if strategy not in valid:
        raise ValueError(f"strategy must be one of {', '.join(map(repr, valid))}; got {strategy!r}")
    if strategy == "random" and not {"imitation", "intrinsic"} <= set(modalities):
        raise ValueError("strategy 'random' needs modalities named 'imitation' and 'intrinsic'")


@dataclasses.dataclass
class LearningResult:
    """What a learning session produced.

    Attributes
    ----------
    records:
        One dict of plain Python values per iteration ``0 … n``: ``iteration``, ``n_demos``,
        ``n_trials``, ``modality``, ``query``, ``value``, ``outcome`` (the goal block at the goal
        step of the new trajectory), EERs and margin (``active`` only), the metrics of the
        evaluation, and for a robot trial ``motion``, ``time_scale``, ``clipped`` and ``refused``
        (what the joint limits did to it, :func:`torchpromp.limits.check_motion`).
    model:
        The model fitted to all trajectories (a ``BayesianProMP``).
    trajectories: (N0 + n, n_steps, D)
        The initial demonstrations, then every trajectory gathered, in order.
    error:
        The exception that stopped the session early, or None.
    """

    records: list[dict]
    model: Any
    trajectories: torch.Tensor
    error: BaseException | None = None


class Learner:
    """A learning session run one iteration at a time.

    Parameters
    ----------
    task:
        The :class:`~torchpromp.Task`; None: the first modality's task (``TypeError`` where no
        modality has one).
    trajectories: (N0, n_steps, D)
        Initial demonstrations (at least ``min_demos``).
    modalities:
        Name -> :class:`~torchpromp.active.Modality`.
    strategy:
        ``"active"`` (Alg 3 over all modalities), ``"random"`` (``"intrinsic"`` with probability
        ``p_intrinsic``, else ``"imitation"``; the paper's 0.36 baseline) or a modality name.
    make_model:
        ``trajectories (N, n_steps, D) -> fitted model`` (fixed settings and seed: deterministic
        refits).
    evaluate:
        ``model -> dict`` of metrics, recorded at iteration 0, every ``evaluate_every``-th
        iteration and at iteration ``n_iterations`` (when given), or at iteration 0 and the
        iterations of ``evaluate_at``; None for none.
    seed:
        Seeds the generator of the random choices and of the optimisers.
    p_intrinsic, goal_grid:
        Probability of IM of ``"random"``; goals ``(G, q)`` of the expected entropy of Alg 3.
    n_iterations:
        Planned number of iterations (for the last evaluation; :meth:`run`'s default).
    evaluate_every, min_demos, callback:
        Evaluation period; fewest initial trajectories; called with each new record.
    evaluate_at:
        Iterations to evaluate at (besides iteration 0) instead of the period, e.g.
        ``(4, 10, 12, 20)``: an expensive ``evaluate`` measured only where it is compared.

    Attributes
    ----------
    model, records, iteration, task:
        The current fit, the records so far, the number of iterations done, the task.

    A demonstrator or executor (or anything else in a step) that raises stops the step with that
    same exception; before it propagates, the data gathered so far is attached to it as
    ``exc.partial_result`` (a :class:`LearningResult`) and the learner keeps it too
    (:meth:`result`): nothing is lost.
    """

    def __init__(
        self,
        task: Task | None,
        trajectories: Any,
        modalities: Mapping[str, Modality],
        strategy: str = "active",
        *,
        make_model: Callable[[torch.Tensor], Any],
        evaluate: Callable[[Any], dict] | None = None,
        seed: int = 0,
        p_intrinsic: float = 0.36,
        goal_grid: torch.Tensor | None = None,
        n_iterations: int | None = None,
        evaluate_every: int = 1,
        min_demos: int = 2,
        callback: Callable[[dict], None] | None = None,
        evaluate_at: Collection[int] | None = None,
    ) -> None:
        task = session_task(
            task, list(modalities.values()) if isinstance(modalities, Mapping) else []
        )
        if not isinstance(modalities, Mapping) or not all(
            isinstance(m, Modality) for m in modalities.values()
        ):
            raise TypeError("modalities must map names to torchpromp.active.Modality instances")
        _check_strategy(strategy, modalities)
        if not 0.0 <= p_intrinsic <= 1.0:
            raise ValueError(f"p_intrinsic must lie in [0, 1]; got {p_intrinsic!r}")
        self.n_iterations = (
            None if n_iterations is None else check_int(n_iterations, "n_iterations", 0)
        )
        self.evaluate_every = check_int(evaluate_every, "evaluate_every", 1)
        self.evaluate_at = (
            None if evaluate_at is None else frozenset(check_iterations(evaluate_at, "evaluate_at"))
        )
        trajs = task.check_trajectories(trajectories)
        if trajs.dim() != 3 or trajs.shape[0] < min_demos:
            raise ValueError(
                f"trajectories must be (N, T, D) with N >= {min_demos} initial demonstrations for "
                f"strategy {strategy!r}; got shape {tuple(trajs.shape)}"
            )
        self.strategy, self.modalities, self.p_intrinsic = (
            strategy,
            dict(modalities),
            float(p_intrinsic),
        )
        self.make_model, self.evaluate, self.callback = make_model, evaluate, callback
        self.goal_grid = goal_grid
        self.generator = torch.Generator().manual_seed(check_int(seed, "seed"))
        self._data = list(trajs)
        self.n_demos, self.n_trials, self.iteration = len(self._data), 0, 0
        self.records: list[dict] = []
        self.error: BaseException | None = None
        self.model = make_model(trajs)
        self.task = task
        self._guarded(lambda: self._record(0, {"modality": None}))

    # ------------------------------------------------------------------ state
    @property
    def trajectories(self) -> torch.Tensor:
        """All trajectories so far ``(N, n_steps, D)``: the initial ones, then the gathered ones."""
        return torch.stack(self._data)

    def result(self) -> LearningResult:
        """The records, the current model and all trajectories so far."""
        return LearningResult(list(self.records), self.model, self.trajectories, self.error)

    def _record(self, iteration: int, extra: dict) -> dict:
        rec = {"iteration": iteration, "n_demos": self.n_demos, "n_trials": self.n_trials, **extra}
        if self.evaluate_at is not None:
            due = iteration == 0 or iteration in self.evaluate_at
        else:
            due = iteration % self.evaluate_every == 0 or iteration == self.n_iterations
        if self.evaluate is not None and due:
            rec.update(self.evaluate(self.model))
        self.records.append(rec)
        if self.callback is not None:
            self.callback(rec)
        return rec

    def _guarded(self, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except Exception as exc:
            self.error = exc
            exc.partial_result = self.result()
            exc.add_note(
                f"torchpromp: the learning session stopped during iteration {self.iteration + 1}; the "
                f"{len(self._data)} trajectories and {len(self.records)} records gathered so far are "
                "in exc.partial_result (a LearningResult)"
            )
            raise

    # ------------------------------------------------------------------ the loop
    def _choose(self) -> tuple[str, Any, dict]:
        extra: dict = {}
        if self.strategy == "active":
            names = list(self.modalities)
            choice = choose_modality(
                [self.modalities[n] for n in names],
                self.model,
                self.generator,
                self.goal_grid,
                self.task,
            )
            name, proposal = choice.name, choice.proposals[choice.index]
            extra.update(
                {f"eer_{n}": e for n, e in zip(names, choice.eers)},
                margin=choice.margin,
                expected_entropy=choice.expected_entropy,
            )
        else:
            if self.strategy == "random":
                draw = float(torch.rand((), generator=self.generator))
                name = "intrinsic" if draw < self.p_intrinsic else "imitation"
            else:
                name = self.strategy
            proposal = self.modalities[name].propose(self.model, self.generator)
        return name, proposal, extra

    def _step(self) -> dict:
        name, proposal, extra = self._choose()
        modality = self.modalities[name]
        modality.last_motion = None
        new = modality.execute(proposal)
        self._data.append(torch.as_tensor(new, dtype=torch.float64))
        self.n_demos += int(modality.is_demonstration)
        self.n_trials += int(not modality.is_demonstration)
        self.model = self.make_model(torch.stack(self._data))
        self.iteration += 1
        extra.update(
            modality=name,
            query=proposal.query.tolist(),
            value=proposal.value,
            outcome=self.task.outcome(self._data[-1]).tolist(),
        )
        if modality.last_motion is not None:  # a robot trial: what the joint limits did to it
            extra.update(modality.last_motion.record())
        return self._record(self.iteration, extra)

    def step(self) -> dict:
        """One iteration: choose (Alg 3 or the strategy), query, refit, evaluate -> its record."""
        return self._guarded(self._step)

    def run(self, n_iterations: int | None = None) -> LearningResult:
        """Step until ``n_iterations`` iterations are done (default: the planned number)."""
        target = (
            self.n_iterations
            if n_iterations is None
            else check_int(n_iterations, "n_iterations", 0)
        )
        if target is None:
            raise ValueError("n_iterations must be given (here or when the Learner is built)")
        while self.iteration < target:
            self.step()
        return self.result()


# ------------------------------------------------------------------------- task-first entry point


def task_modalities(
    task: Task, names: Sequence[str] | None = None, **options: Any
) -> dict[str, Modality]:
    """The modalities ``names`` for ``task`` (default: those of ``imitation`` / ``intrinsic`` it supports).

    Imitation needs ``task.demonstrate``; intrinsic motivation and goal feedback need
    ``task.execute``. ``options`` (``alpha``, ``optimizer``, ``beta``, ``density``, ``price``) go
    to the modalities that take them.
    """
    needs = {"imitation": "demonstrate", "intrinsic": "execute", "goal_feedback": "execute"}
    if names is None:
        names = [n for n in ("imitation", "intrinsic") if getattr(task, needs[n]) is not None]
        if not names:
            raise ValueError(
                f"task {task.name!r} has neither demonstrate nor execute: nothing to learn from"
            )
    out = {}
    for name in names:
        if name not in MODALITIES:
            raise ValueError(
                f"modality must be one of {', '.join(map(repr, MODALITIES))}; got {name!r}"
            )
        if getattr(task, needs[name]) is None:
            raise ValueError(
                f"modality {name!r} needs Task.{needs[name]}, which task {task.name!r} does not have"
            )
        kwargs = {
            k: v
            for k, v in options.items()
            if k in ("alpha", "optimizer", "price")
            or (name == "intrinsic" and k in ("beta", "density"))
        }
        out[name] = make_modality(name, task, **kwargs)
    return out


def learn(
    task: Task,
    trajectories: Any,
    strategy: str = "active",
    n_iterations: int = 5,
    seed: int = 0,
    *,
    modalities: Mapping[str, Modality] | Sequence[str] | None = None,
    n_basis: int = 30,
    make_model: Callable[[torch.Tensor], Any] | None = None,
    evaluate: Callable[[Any], dict] | None = None,
    goal_grid: torch.Tensor | None = None,
    p_intrinsic: float = 0.36,
    evaluate_every: int = 1,
    alpha: float = 0.5,
    optimizer: str = "newton",
    beta: float = 1.0,
    density: str = "log",
    callback: Callable[[dict], None] | None = None,
    model_options: Mapping[str, Any] | None = None,
    evaluate_at: Collection[int] | None = None,
) -> LearningResult:
    """Learn ``task`` from demonstrations ``trajectories (N0, n_steps, D)`` by active learning.

    Builds a :class:`~torchpromp.BayesianProMP` for the task's blocks (``n_basis`` RBFs per
    dimension and the paper's BGMM priors, seeded with ``seed``), the modalities the task supports
    (imitation needs ``task.demonstrate``, intrinsic motivation ``task.execute``), runs
    ``n_iterations`` of ``strategy`` and returns the records, the final model and all trajectories.

    Robot trials follow the task's ``limit_policy`` (:func:`torchpromp.limits.check_motion`, the
    policy of ``torchpromp teach`` too): a movement outside the joint position limits is refused
    (:class:`~torchpromp.limits.MotionRefused` stops the session, nothing is executed) and one
    faster than the velocity limits is slowed down; clipping happens only with
    ``task.replace(limit_policy="clip")``. Each trial's record says what was done.

    Parameters
    ----------
    task:
        The :class:`~torchpromp.Task`.
    trajectories: (N0, n_steps, D)
        Initial demonstrations (N0 >= 2), a tensor or a list of ``(n_steps, D)``.
    strategy:
        ``"active"`` (Alg 3), ``"random"`` (IM with probability ``p_intrinsic``) or a modality
        name: ``"imitation"`` (Alg 1), ``"intrinsic"`` (Alg 2), ``"goal_feedback"``.
    n_iterations, seed:
        Iterations to run; the seed of the model and of every random choice (same seed, same result).
    modalities:
        Name -> :class:`~torchpromp.active.Modality`, or names for :func:`task_modalities`;
        default: what the task supports (plus ``strategy`` if it names another modality).
    n_basis, make_model, model_options:
        RBFs per dimension; or a ``trajectories -> fitted model`` factory of one's own; extra
        :class:`~torchpromp.BayesianProMP` keywords (``n_components``, priors, BGMM options).
    evaluate:
        ``model -> dict`` of metrics per iteration (default ``task.cost``, if any).
    goal_grid:
        ``(G, q)`` goals of Alg 3's expected entropy (default
        :func:`~torchpromp.active.default_ee_grid`).
    p_intrinsic, evaluate_every, evaluate_at, callback:
        As for :class:`Learner`.
    alpha, optimizer, beta, density:
        Acquisition settings of the modalities (Chernoff exponent, maximiser of
        ``torchpromp.optim``, Alg 2's density weight and form).

    Returns
    -------
    LearningResult
        ``records`` (one per iteration 0 … n_iterations), ``model``, ``trajectories``
        ``(N0 + n_iterations, n_steps, D)``.

    Raises
    ------
    ValueError
        For a bad task / trajectories / strategy; an exception of the task's callables stops the
        session and carries the data gathered so far as ``exc.partial_result``.
    """
    if not isinstance(task, Task):
        raise TypeError(f"task must be a torchpromp.Task; got {type(task).__name__}")
    seed = check_int(seed, "seed")
    options = {"alpha": alpha, "optimizer": optimizer, "beta": beta, "density": density}
    if modalities is None or not isinstance(modalities, Mapping):
        names = None if modalities is None else list(modalities)
        if names is None and strategy not in STRATEGIES and strategy in MODALITIES:
            names = [strategy]
        modalities = task_modalities(task, names, **options)
    if make_model is None:
        from ..basis import RBFBasis
        from ..promp import BayesianProMP

        basis = RBFBasis(n_basis=check_int(n_basis, "n_basis", 1), n_steps=task.n_steps)
        extra = dict(model_options or {})
        extra.setdefault("random_state", int(seed))

        def make_model(data: torch.Tensor):
            return BayesianProMP(basis, blocks=dict(task.blocks), **extra).fit(data)

    if evaluate is None and task.cost is not None:
        evaluate = task.run_cost
    learner = Learner(
        task,
        trajectories,
        modalities,
        strategy,
        make_model=make_model,
        evaluate=evaluate,
        seed=seed,
        p_intrinsic=p_intrinsic,
        goal_grid=goal_grid,
        n_iterations=n_iterations,
        evaluate_every=evaluate_every,
        evaluate_at=evaluate_at,
        callback=callback,
    )
    return learner.run()
