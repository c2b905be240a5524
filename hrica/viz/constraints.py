r"""Live view of the evasion layer's constraints (issue #12): the pairs that bind, the task's yield.

For one :class:`~hrica.safety.EvasionResult`, a pair row −∇ηᵀu ≤ b (obstacle, fixture or self
pair) has the **slack** s = b_λ − (−∇ηᵀu) ≥ 0 [m/s]: how much faster the pair could still
approach before its damper (or separation, or the SSM's approach cap) binds; s = 0 is a row at
its bound, one the QP's solution is pressed against. b_λ is the bound the QP enforced: b, or
for a soft row of a relaxed solution (two people squeezing the arm, :mod:`hrica.safety.qp`)
b + λ* max(−b, 0) — a relaxed retreat demand that binds is drawn as binding. Drawn
(:func:`constraint_picture`, :meth:`hrica.viz.LiveView.show_constraints`):

* every pair row with s ≤ ``slack_range`` as the segment between its two witness points (the
  link's and the obstacle's, or the two capsules' of a self pair), coloured by s against
  ``slack_range`` (:func:`~hrica.viz.distance_colour` of s: red at the bound, yellow at half
  the range, green at the range);
* each *active* row (at its bound) also as an arrow at the link's witness point, away from
  the other body (the direction the damper pushes the link), ``arrow_length`` long;
* the tool's deviation from its reference: the segment from the tool position p to the
  reference position p_d [m] (orange), its length ‖p_d − p‖ in :attr:`ConstraintPicture.deviation`.

Layer ``constraints`` of the live view (``constraints/pairs``, ``constraints/active``,
``constraints/tool``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive
from ..exceptions import InvalidParameterError
from .colours import distance_colour
from .shapes import TriangleMesh, arrow_mesh

__all__ = [
    "DEVIATION_COLOUR",
    "ConstraintPicture",
    "constraint_picture",
    "constraint_segments",
    "draw_constraints",
]

#: The tool's deviation segment p → p_d (orange).
DEVIATION_COLOUR = (1.0, 0.5, 0.0)
_PAIR_KINDS = ("obstacle", "fixture", "self")


class ConstraintPicture(NamedTuple):
    """What :meth:`~hrica.viz.LiveView.show_constraints` draws (k pair rows).

    Attributes:
        rows: Index of each drawn row in ``EvasionResult.rows``, shape (k,).
        kind: ``obstacle``, ``fixture`` or ``self`` per row. label: The row's label.
        link_points: Witness point on the link, shape (k, 3) [m].
        other_points: Witness point on the other body, shape (k, 3) [m].
        slack: s = b_λ − (−∇ηᵀu) ≥ 0, shape (k,) [m/s] (module docstring).
        active: The row is at its enforced bound b_λ (|s| ≤ 10⁻⁹ m/s:
            ``EvasionResult.active``), shape (k,).
        slack_range: Rows with s ≤ this are drawn [m/s]; the colour scale.
        tool: The tool position p, shape (3,) [m] (None: not drawn).
        reference: The reference position p_d, shape (3,) [m] (None: not drawn).
    """

    rows: NDArray[np.intp]
    kind: tuple[str, ...]
    label: tuple[str, ...]
    link_points: NDArray[np.float64]
    other_points: NDArray[np.float64]
    slack: NDArray[np.float64]
    active: NDArray[np.bool_]
    slack_range: float
    tool: NDArray[np.float64] | None = None
    reference: NDArray[np.float64] | None = None

    @property
    def deviation(self) -> float:
        """‖p_d − p‖ [m] (NaN without a tool and reference)."""
        if self.tool is None or self.reference is None:
            return float("nan")
        return float(np.linalg.norm(self.reference - self.tool))


def constraint_picture(
    result: Any,
    tool: ArrayLike | None = None,
    reference: ArrayLike | None = None,
    *,
    slack_range: float = 0.05,
) -> ConstraintPicture:
    """The pair rows of ``result`` (an :class:`~hrica.safety.EvasionResult`) within
    ``slack_range`` [m/s] of their bound (0: the active rows only), and the tool's deviation.

    Args:
        result: The evasion layer's result of the cycle (e.g. ``SafeStep.evasion``).
        tool: The tool (end-effector) position p, shape (3,) [m], or None.
        reference: Its reference position p_d, shape (3,) [m], or None.
        slack_range: Slack up to which rows are drawn [m/s] (≥ 0).

    Raises:
        InvalidParameterError: ``result`` is not an evasion result, or bad shapes.
    """
    rows = getattr(result, "rows", None)
    if rows is None or not hasattr(result, "rate") or not hasattr(rows, "witness"):
        raise InvalidParameterError(
            f"result must be a hrica.safety.EvasionResult, got {type(result).__name__}"
        )
    slack_range = positive(slack_range, "slack_range", allow_zero=True)
    sol = result.solution
    b = np.asarray(rows.b if sol.bound is None else sol.bound, dtype=np.float64)  # b_λ
    slack = b - np.asarray(result.rate, dtype=np.float64)
    active = np.asarray(sol.active, dtype=bool)
    pair = np.array([k in _PAIR_KINDS for k in rows.kind], dtype=bool)
    if rows.witness is None:
        raise InvalidParameterError("the result's rows carry no witness points")
    finite = np.isfinite(rows.witness).all(axis=(1, 2)) if len(slack) else pair
    show = pair & finite & (active | (slack <= slack_range))
    idx = np.flatnonzero(show)
    p = None if tool is None else as_vector(tool, 3, "tool", InvalidParameterError)
    r = None if reference is None else as_vector(reference, 3, "reference", InvalidParameterError)
    return ConstraintPicture(
        idx, tuple(rows.kind[i] for i in idx), tuple(rows.label[i] for i in idx),
        rows.witness[idx, 0].copy(), rows.witness[idx, 1].copy(),
        np.maximum(slack[idx], 0.0), active[idx], slack_range, p, r,
    )  # fmt: skip


def constraint_segments(picture: ConstraintPicture) -> tuple[NDArray, NDArray]:
    """The witness segments of ``picture``: points (2k, 3) [m] and their colours (2k, 3)."""
    rgb = distance_colour(picture.slack, picture.slack_range) if picture.slack_range > 0 else (
        np.tile([1.0, 0.0, 0.0], (len(picture.slack), 1))
    )  # fmt: skip
    seg = np.stack([picture.link_points, picture.other_points], axis=1).reshape(-1, 3)
    return seg, np.repeat(rgb, 2, axis=0)


def _active_arrows(picture: ConstraintPicture, length: float) -> TriangleMesh:
    """Arrows at the link witness of each active row, away from the other body."""
    a = picture.active
    p, o = picture.link_points[a], picture.other_points[a]
    d = p - o
    norm = np.linalg.norm(d, axis=1)
    keep = norm > 1e-9  # in contact the witnesses coincide: no direction to draw
    unit = d[keep] / norm[keep][:, None]
    return arrow_mesh(p[keep], unit * length, np.tile([1.0, 0.0, 0.0], (int(keep.sum()), 1)))


def draw_constraints(view: Any, picture: ConstraintPicture, arrow_length: float = 0.08) -> None:
    """Send ``picture`` (or a mapping of its fields, as a frame carries it) to a
    :class:`~hrica.viz.LiveView` (called in its drawing process by
    :meth:`~hrica.viz.LiveView.show_constraints`)."""
    if isinstance(picture, Mapping):
        picture = ConstraintPicture(**picture)
    if not isinstance(picture, ConstraintPicture):
        raise InvalidParameterError(
            f"picture must be a ConstraintPicture, got {type(picture).__name__}"
        )
    seg, rgb = constraint_segments(picture)
    view._set_segments("constraints/pairs", seg, rgb)
    view._set_mesh("constraints/active", _active_arrows(picture, arrow_length), lit=False)
    if picture.tool is not None and picture.reference is not None:
        pts = np.stack([picture.tool, picture.reference])
        view._set_segments("constraints/tool", pts, np.tile(DEVIATION_COLOUR, (2, 1)))
    else:
        view._set_segments("constraints/tool", np.zeros((0, 3)), np.zeros((0, 3)))
