"""Observability analysis of a :class:`~driveobs.model.Model` (the paper's sections 2-4).

- :mod:`.lie`, :mod:`.matrix`: Lie derivatives of the outputs and the observability matrix (eq. 2-4);
- :mod:`.rank`, :mod:`.taylor`, :mod:`.canonical`: the generic rank (exact, from Taylor jets over a prime
  field), the kernel at generic points and the rank at a point;
- :mod:`.determinant`, :mod:`.conditions`: the determinant in the rotor frame, its singular set, the
  observability vector of synchronous machines and the conditions of induction machines (section 4);
- :mod:`.measures`, :mod:`.gramian`: numeric measures along a trajectory and empirical Gramians.

Each name below is imported from its module on first use (see :mod:`driveobs.lazy`). The function
``determinant`` is :func:`driveobs.observability.determinant.determinant` (the name is its module's).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .canonical import canonical_model as canonical_model
    from .conditions import InductionConditions as InductionConditions
    from .conditions import ObservabilityVector as ObservabilityVector
    from .conditions import UnobservabilityLine as UnobservabilityLine
    from .conditions import induction_conditions as induction_conditions
    from .conditions import observability_vector as observability_vector
    from .conditions import unobservability_line as unobservability_line
    from .determinant import SingularSet as SingularSet
    from .determinant import rotor_frame_determinant as rotor_frame_determinant
    from .determinant import singular_set as singular_set
    from .gramian import Gramian as Gramian
    from .gramian import empirical_gramian as empirical_gramian
    from .gramian import sliding_gramians as sliding_gramians
    from .lie import lie_derivatives as lie_derivatives
    from .matrix import ObservabilityMatrix as ObservabilityMatrix
    from .matrix import Row as Row
    from .matrix import full_rows as full_rows
    from .matrix import kalman_criterion as kalman_criterion
    from .matrix import observability_matrix as observability_matrix
    from .matrix import parse_rows as parse_rows
    from .measures import TrajectoryMeasures as TrajectoryMeasures
    from .measures import measures_along as measures_along
    from .measures import measures_at as measures_at
    from .rank import GenericKernel as GenericKernel
    from .rank import GenericRank as GenericRank
    from .rank import NumericRank as NumericRank
    from .rank import PointRank as PointRank
    from .rank import generic_kernel as generic_kernel
    from .rank import generic_rank as generic_rank
    from .rank import numeric_rank as numeric_rank
    from .rank import rank_at as rank_at

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "lie_derivatives": ".lie",
    "ObservabilityMatrix": ".matrix",
    "Row": ".matrix",
    "full_rows": ".matrix",
    "kalman_criterion": ".matrix",
    "observability_matrix": ".matrix",
    "parse_rows": ".matrix",
    "GenericKernel": ".rank",
    "GenericRank": ".rank",
    "NumericRank": ".rank",
    "PointRank": ".rank",
    "generic_kernel": ".rank",
    "generic_rank": ".rank",
    "numeric_rank": ".rank",
    "rank_at": ".rank",
    "canonical_model": ".canonical",
    "SingularSet": ".determinant",
    "rotor_frame_determinant": ".determinant",
    "singular_set": ".determinant",
    "InductionConditions": ".conditions",
    "ObservabilityVector": ".conditions",
    "UnobservabilityLine": ".conditions",
    "induction_conditions": ".conditions",
    "observability_vector": ".conditions",
    "unobservability_line": ".conditions",
    "TrajectoryMeasures": ".measures",
    "measures_along": ".measures",
    "measures_at": ".measures",
    "Gramian": ".gramian",
    "empirical_gramian": ".gramian",
    "sliding_gramians": ".gramian",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
