"""Layout of the flat observation vector (one place; the env encodes and agents decode with it).

All entries are float32, SI units, world frame (see :mod:`cfsr_gym.conventions`). Sizes are for a robot
with n arm joints (nq = 6 + n), B collision bodies of which B_a are arm bodies (every body but the base)
and K obstacle slots; the paper robot has n = 6, B = 6, B_a = 5, and the env K = 3 (82 floats):

=================  =====  ==================================================================
name               size   meaning
=================  =====  ==================================================================
q                  6+n    r_T (m), phi ZYX (rad), theta (rad)
qdot               6+n    r_T_dot (m/s), phi_dot (rad/s), theta_dot (rad/s)
ee_pos             3      r_e, end-effector point (m)
ee_vel             3      r_e_dot (m/s)
goal               3      r_ef, grasp point (m)
goal_vec           3      r_d = r_ef - r_e (m)
distance           1      d = ||r_d|| (m)
manipulability     1      M of paper eq. (3)
clearance          B      minimum surface distance of each robot body (paper: base, link1..5) to
                          any obstacle (m), capped at ``clearance_cap``; the target counts for
                          every body except the end-effector link
self_clearance     B_a    minimum surface distance of each arm body (paper: link1..link5) to the
                          base and to every non-adjacent arm body (m), capped at ``clearance_cap``
ee_clearance       1      surface distance of the end-effector link to the target (m), capped;
                          0 at the grasp contact, so it tells the face is near before the goal is
approach_vec       3      r_a - r_e: from the end-effector to the approach aim point
                          (:func:`cfsr_gym.envs.task.approach_vector`, m); equals r_d once the EE
                          is lined up with the approach direction e_p
approach_dir       3      ``approach_vec / (|approach_vec| + 5 mm)``
                          (:func:`cfsr_gym.envs.task.approach_direction`, 1): the direction to the
                          aim point at every scale (|.| ~ 1 far away, -> 0 at the aim point), so the
                          last centimetres are as visible to a policy as the first metre
obstacles          4*K    per obstacle slot: centre (3, m) and bounding radius (1, m); empty
                   (5*K)  slots are all zero; with ``shape_codes`` (``CFSR/ReachClutter-v0``) a fifth
                          entry per slot: 1 sphere, 2 box, 3 mesh (0 empty)
fuel               1      fuel remaining (kg)
segment            1      0 obstacle-free, 1 collision avoidance, 2 safety (paper Table 1)
last_action        6+n    previous normalised action in [-1, 1]
=================  =====  ==================================================================

Total size ``3 (6 + n) + B + B_a + 4 K + 23``; with B_a = B - 1 (the base has geometry) that is
``3 (6 + n) + 2 B + 4 K + 22``: 82 for the paper robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

# The segment field's values; the task owns them (re-exported for older imports).
from cfsr_gym.envs.task import SEGMENT_AVOID, SEGMENT_FREE, SEGMENT_SAFETY  # noqa: F401

#: Python scalar types a one-number field takes as is (numpy scalars too).
_SCALARS = (float, int, bool)
#: Array dtypes the fast path takes (their tolist() is exact, so one rounding to float32 as before).
_FLOATS = (np.dtype(np.float64), np.dtype(np.float32))

#: Field names and sizes of the paper robot (n = 6 joints, 6 bodies); -1: 4 per obstacle slot. Other
#: robots: :meth:`ObservationLayout.fields`.
FIELDS: tuple[tuple[str, int], ...] = (
    ("q", 12),
    ("qdot", 12),
    ("ee_pos", 3),
    ("ee_vel", 3),
    ("goal", 3),
    ("goal_vec", 3),
    ("distance", 1),
    ("manipulability", 1),
    ("clearance", 6),
    ("self_clearance", 5),
    ("ee_clearance", 1),
    ("approach_vec", 3),
    ("approach_dir", 3),
    ("obstacles", -1),  # 4 * max_obstacles
    ("fuel", 1),
    ("segment", 1),
    ("last_action", 12),
)


#: Fields whose size follows the robot: nq = 6 + n, the bodies B and the arm bodies B_a.
_SIZED_BY = {"q": "nq", "qdot": "nq", "last_action": "nq", "clearance": "bodies", "self_clearance": "arm"}


@dataclass(frozen=True)
class ObservationLayout:
    """Slices of each named field in the flat observation for ``max_obstacles`` obstacle slots and a robot
    of ``n_joints`` arm joints with ``n_bodies`` collision bodies, ``n_arm_bodies`` of them on the arm
    (default ``n_bodies - 1``: all but the base); the defaults are the paper robot's (82 floats with 3
    slots). Size: module docstring; :meth:`for_robot` reads the counts off a robot model."""

    max_obstacles: int = 3
    n_joints: int = 6
    n_bodies: int = 6
    n_arm_bodies: int | None = None
    shape_codes: bool = False
    """Each obstacle slot carries a shape code after its bounding sphere (5 floats instead of 4)."""

    def __post_init__(self) -> None:
        for name, low in (("max_obstacles", 0), ("n_joints", 1), ("n_bodies", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f"ObservationLayout.{name} must be an integer >= {low}, got {v!r}")
        if self.n_arm_bodies is None:
            object.__setattr__(self, "n_arm_bodies", self.n_bodies - 1)
        if not 0 <= self.n_arm_bodies <= self.n_bodies:
            raise ValueError(
                f"ObservationLayout.n_arm_bodies must lie in 0..n_bodies={self.n_bodies}, "
                f"got {self.n_arm_bodies}"
            )

    @classmethod
    def for_robot(cls, robot, max_obstacles: int = 3, shape_codes: bool = False) -> ObservationLayout:
        """The layout of a :class:`~cfsr_gym.dynamics.RobotModel` (its joints, bodies and arm bodies)."""
        names = robot.body_names
        return cls(
            max_obstacles=max_obstacles,
            n_joints=robot.n_joints,
            n_bodies=len(names),
            n_arm_bodies=sum(1 for b in names if b != "base"),
            shape_codes=bool(shape_codes),
        )

    @property
    def slot_width(self) -> int:
        """Floats per obstacle slot: 4 (centre, bounding radius), 5 with ``shape_codes``."""
        return 5 if self.shape_codes else 4

    def obstacle_spheres(self, obs_fields: dict[str, np.ndarray]) -> np.ndarray:
        """(K, 4) centre and bounding radius of every slot of a decoded observation (empty slots zero)."""
        return np.asarray(obs_fields["obstacles"], dtype=float).reshape(-1, self.slot_width)[:, :4]

    @property
    def nq(self) -> int:
        """Generalized coordinates 6 + n."""
        return 6 + self.n_joints

    def fields(self) -> tuple[tuple[str, int], ...]:
        """(name, size) of every field, in order, for this robot and number of obstacle slots."""
        sizes = {"nq": self.nq, "bodies": self.n_bodies, "arm": self.n_arm_bodies}
        out = []
        for name, n in FIELDS:
            if n < 0:
                n = self.slot_width * self.max_obstacles
            elif name in _SIZED_BY:
                n = sizes[_SIZED_BY[name]]
            out.append((name, n))
        return tuple(out)

    @cached_property
    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for name, n in self.fields():
            out[name] = slice(i, i + n)
            i += n
        return out

    @cached_property
    def size(self) -> int:
        return max(s.stop for s in self.slices.values())

    @cached_property
    def _spans(self) -> tuple[tuple[str, int, int], ...]:
        return tuple((name, s.start, s.stop) for name, s in self.slices.items())

    def encode(self, **values: np.ndarray) -> np.ndarray:
        """Build the float32 vector from every field (missing or mis-sized fields raise)."""
        spans = self._spans
        if len(values) == len(spans):
            # every field given once (the env's step): the numbers in layout order as one Python list, made
            # a float32 vector in one conversion (the same float64 -> float32 rounding as converting each
            # field; a quarter of the cost of writing the fields one slice at a time)
            parts: list = []
            try:
                for name, a, b in spans:
                    v = values[name]
                    if type(v) is np.ndarray:
                        if v.size != b - a or v.dtype not in _FLOATS:  # (ints, complex: checked path)
                            break
                        parts += v.ravel().tolist()
                    elif b - a == 1 and (type(v) in _SCALARS or isinstance(v, np.number)):
                        parts.append(v)
                    else:
                        break
                else:
                    return np.array(parts, dtype=np.float32)
            except KeyError:
                pass
        return self._encode_checked(values)

    def _encode_checked(self, values: dict) -> np.ndarray:
        """:meth:`encode` field by field, with the errors that say what is missing, unknown or mis-sized."""
        out = np.zeros(self.size, dtype=np.float32)
        sl = self.slices
        missing = set(sl) - set(values)
        if missing:
            raise ValueError(f"observation fields missing: {sorted(missing)}")
        for name, value in values.items():
            if name not in sl:
                raise ValueError(f"unknown observation field {name!r}; valid: {list(sl)}")
            v = np.asarray(value, dtype=np.float32).ravel()
            width = sl[name].stop - sl[name].start
            if v.size != width:
                raise ValueError(f"observation field {name!r} needs {width} values, got {v.size}")
            out[sl[name]] = v
        return out

    def decode(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Split a flat observation (or a batch, last axis) into named float64 arrays."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape[-1] != self.size:
            raise ValueError(f"observation must have last dimension {self.size}, got shape {obs.shape}")
        return {name: obs[..., s] for name, s in self.slices.items()}
