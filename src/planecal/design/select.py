"""Pose selection on any robot: choose the touches of a candidate set that maximise an index.

``select_touches`` is what ``planecal select`` and ``planecal plan`` run: the plane problem
``assemble`` builds (a description: the reference plane fitted to the nominal tips, one more
plane per label), its Jacobian with the component along the nominal residual removed
(``PlaneProblem.projected_jacobian``: the common scale of the lengths is then undeterminable
for recorded touches as for noise-free candidates), auto-fix of what the candidates cannot
determine (``observability.auto_fix``, e.g. one length for the scale), the exchange
selection of ``design.poses.select``, and a random choice of as many touches as reference.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.core.problem import PlaneProblem, Touches
from planecal.design.defaults import INDEX_CHOICES
from planecal.design.plan import reasons_in_terms
from planecal.design.poses import IntArray, Selection, select, subset_index
from planecal.errors import InputError
from planecal.identification.observability import Indices, auto_fix, indices
from planecal.identification.stages import assemble_in_terms
from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]

RANDOM_REFERENCE = 200
"""Random subsets of the same size drawn as the 'random choice' reference."""


@dataclass(frozen=True)
class TouchSelection:
    """Result of ``select_touches``.

    ``indices`` (count,) sorted row numbers of the chosen candidates; ``problem`` the plane
    problem of all candidates with the auto-fixed names held; ``auto_fixed`` and ``reasons``
    what auto-fix held and why (one line each; empty when ``fixed`` was given); ``exchange``
    the selection's start and final index values; ``seconds`` its run time; ``reference``
    the index of ``RANDOM_REFERENCE`` random subsets of the same size; ``selected`` every
    index of the chosen set.
    """

    indices: IntArray
    candidates: int
    index: str
    problem: PlaneProblem
    free: tuple[str, ...]
    auto_fixed: tuple[str, ...]
    reasons: tuple[str, ...]
    exchange: Selection
    seconds: float
    reference: FloatArray
    selected: Indices

    @property
    def count(self) -> int:
        return int(self.indices.size)


def select_touches(robot: Model | RobotDescription, touches: Touches, count: int,
                   index: str = "O4", fixed: tuple[str, ...] | None = None,
                   rng: np.random.Generator | None = None, *,
                   progress: Callable[[int], object] | None = None,
                   fixed_entries: dict[str, float | None] | None = None) -> TouchSelection:
    """Choose ``count`` of ``touches`` maximising ``index`` (O1..O5) on the nominal robot.

    ``fixed``: parameters held (an identification model's at the values in ``robot``);
    ``fixed_entries``: a description's DH-table entries held in the user's terms
    (``stages.assemble_in_terms``); neither holds what auto-fix chooses (at least the scale:
    one length; its reasons in the user's terms for a description). ``rng`` draws the
    random reference (default seed 0). ``progress`` is called with the exchange rounds.
    """
    if index not in INDEX_CHOICES:
        raise InputError(f"option index={index}: choose from {', '.join(INDEX_CHOICES)}")
    rng = np.random.default_rng(0) if rng is None else rng
    asm, _ = assemble_in_terms(robot, touches, fixed=fixed or (), fixed_entries=fixed_entries)
    problem = asm.problem
    J, _ = problem.projected_jacobian()
    free = problem.free
    more: tuple[str, ...] = ()
    reasons: tuple[str, ...] = ()
    if fixed is None and not fixed_entries:
        more, why = auto_fix(J, free, values=problem.phi_bar[problem.free_index()])
        reasons = reasons_in_terms(asm, why)
        if more:
            keep = [k for k, nm in enumerate(free) if nm not in more]
            free = tuple(free[k] for k in keep)
            J = J[:, keep]
            problem = replace(problem, fixed=problem.fixed + more)
    if not len(free) <= count <= touches.count:
        raise InputError(f"option count={count}: need {len(free)} (free parameters) <= count "
                         f"<= {touches.count} (candidates)")
    t0 = time.perf_counter()
    res = select(J, count, index=index, progress=progress)
    dt = time.perf_counter() - t0
    ref = subset_index(J, np.argsort(rng.random((RANDOM_REFERENCE, touches.count)),
                                     axis=1)[:, :count], index)
    return TouchSelection(indices=res.indices, candidates=touches.count, index=index,
                          problem=problem, free=free, auto_fixed=more, reasons=reasons,
                          exchange=res, seconds=dt, reference=ref,
                          selected=indices(J[res.indices]))
