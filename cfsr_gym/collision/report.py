"""What the collision scene's queries return: :class:`CollisionReport` (:meth:`CollisionScene.check`) and
:class:`DistanceReport` (:meth:`CollisionScene.distances`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CollisionReport:
    """Result of :meth:`CollisionScene.check`."""

    is_collision: bool
    """Any contact other than the grasp contact."""
    pairs: list[tuple[str, str]]
    """Colliding pairs: ``(robot body, object)`` and ``(robot body, robot body)`` (non-adjacent)."""
    grasp_contact: bool
    """The EE body touches the target only within ``grasp_radius`` of the grasp point (the goal)."""


@dataclass(frozen=True)
class DistanceReport:
    """Result of :meth:`CollisionScene.distances`; rows are bodies, columns are objects (target first)."""

    body_names: tuple[str, ...]
    object_names: tuple[str, ...]
    distance: np.ndarray
    """(n_bodies, n_objects) minimum surface distance (m); 0 on overlap; a lower bound where not exact."""
    nearest_points_body: np.ndarray
    """(n_bodies, n_objects, 3) nearest point on the body (W, m); NaN where not exact or overlapping."""
    nearest_points_object: np.ndarray
    """(n_bodies, n_objects, 3) nearest point on the object (W, m); NaN where not exact or overlapping."""
    exact: np.ndarray
    """(n_bodies, n_objects) True where fcl computed the distance, False where it is the broad-phase bound."""
    target_column: int | None
    """Column of the target, or None."""
    ee_row: int | None
    """Row of the EE body, or None."""

    @property
    def clearance_to_obstacles(self) -> np.ndarray:
        """(n_bodies,) distance of each body to its closest obstacle, the target excluded (m)."""
        t, d = self.target_column, self.distance
        if t is not None:
            d = d[:, 1:] if t == 0 else np.delete(d, t, axis=1)
        return d.min(axis=1, initial=np.inf)

    @property
    def clearance_to_target(self) -> np.ndarray:
        """(n_bodies,) distance of each body to the target (m); inf without a target."""
        if self.target_column is None:
            return np.full(len(self.body_names), np.inf)
        return self.distance[:, self.target_column].copy()

    def overall_clearance(self, exclude_ee_target: bool = False) -> float:
        """Smallest body-object distance (m), optionally without the EE-target pair."""
        d = self.distance
        if exclude_ee_target and self.ee_row is not None and self.target_column is not None:
            d = d.copy()
            d[self.ee_row, self.target_column] = np.inf
        return float(d.min(initial=np.inf))
