"""Automatic specification refinement: operators, provenance records and soundness checks.

Pure functions, no training: an operator takes an abstract graph, one of its edges and the
edge policy's evaluation rollouts (:class:`Rollouts`, a TensorDict or a ReplayBuffer), and
returns a :class:`RefinedGraph` (new graph, :class:`RefinementRecord`, edges to retrain, the
local path replacing the edge); :func:`register_operator` adds one's own::

    from autospec.refine import candidates, check_records

    for cand in candidates(graph, ("MG", "MG1"), eval_result.buffer):
        if cand.graph is None:
            print(cand.operator, "declined:", cand.record.reason)
            continue
        ...  # retrain cand.retrain, compare prod(p of cand.local_path) with the threshold
    assert check_records([cand.record]).ok
"""

from .operators import (OPERATOR_ORDER, OPERATORS, Operator, RefineOptions,
                        add_refine, avoid_refine, candidates, operator_names, or_refine,
                        past_refine, reach_refine, register_operator, seq_refine)
from .records import Containment, RefinedGraph, RefinementRecord
from .rollouts import RolloutError, Rollouts, RolloutSource
from .soundness import (ContainmentVerdict, SoundnessReport, TrajectoryCheck, check_containment,
                        check_records, trajectory_soundness)
from .svm import DEFAULT_SOLVERS, Hyperplane, SVMError, fit_linear_svm

__all__ = [
    "Rollouts", "RolloutError", "RolloutSource", "Containment", "RefinementRecord", "RefinedGraph",
    "RefineOptions", "reach_refine", "avoid_refine", "seq_refine", "add_refine", "past_refine",
    "or_refine", "candidates", "OPERATOR_ORDER", "OPERATORS", "Operator",
    "register_operator", "operator_names", "ContainmentVerdict",
    "check_containment", "SoundnessReport", "check_records", "TrajectoryCheck",
    "trajectory_soundness", "Hyperplane", "SVMError", "fit_linear_svm", "DEFAULT_SOLVERS",
]
