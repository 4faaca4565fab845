"""What a deployed controller senses instead of the map: range returns and detected people.

Transport-free (no ROS import); the ROS edges turn ``sensor_msgs/LaserScan``,
``sensor_msgs/PointCloud2`` and ``geometry_msgs/PoseArray`` into arrays (:mod:`.rosmsg`) and
give them to :class:`SensedInputs`, the simulator's own on-board perception (:mod:`nasfm.sim.
onboard`) for one drone:

- **range returns** (:meth:`SensedInputs.observe_scan`): body-frame points (x forward, y left,
  z up) at the scan's stamp go into the local memory (:mod:`nasfm.sim.local_map`) at the
  drone's pose then (its latest odometry); the world the controller plans on has the memory's
  cells as its obstacles instead of the environment file's (:meth:`SensedInputs.world`);
- **detected people** (:meth:`SensedInputs.observe_people`): ground positions in the odometry
  frame, each weighed by the detector's noise at its range from the drone
  (:meth:`~nasfm.sim.people_detector.DetectorParams.sigma_at`), feed the tracker
  (:mod:`nasfm.sim.tracker`); the world's people are the companion's own fix (its odometry: a
  tag or radio fix) and the confirmed tracks, predicted to the command's time.

Every message is checked (:mod:`.guard`'s rules): its stamp a time, later than the last one
of its input; its frame the expected one (the body frame for scans, the odometry frame for
people). A return that is not finite or farther than ``max_range`` is no return (the
messages' own rule: a ``LaserScan`` range outside its bounds is invalid); a detection that is
not finite or beyond ``max_distance`` refuses the whole message. :attr:`SensedInputs.stamps`
gives the core each input's last stamp, for its freshness checks (a scan older than
``scan_max_age`` or detections older than ``people_max_age``: hover).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from ..config import Frozen
from ..sim.local_map import map_initial, map_solids, map_update
from ..sim.onboard import COMPANION_EXCLUDE, sensed_world
from ..sim.people_detector import Detections
from ..sim.range_sensor import yaw_rotation
from ..sim.sensing import SensingParams
from ..sim.state import WorldBatch
from ..sim.tracker import track_step, tracker_initial, with_companion
from .guard import Fault, StampOrder, _fmt, check_frame, check_stamp
from .rosmsg import MAX_POINTS

__all__ = ["SensedInputs", "SensedParams", "check_detections", "check_returns"]


class SensedParams(Frozen):
    """The sensed inputs of a deployed controller (units first)."""

    scan_max_age: float = Field(0.25, gt=0, le=10, description="s, older scan: hover")
    people_max_age: float = Field(0.25, gt=0, le=10, description="s, older detections: hover")
    max_range: float = Field(50.0, gt=0, description="m, a farther return is no return")
    max_distance: float = Field(1e4, gt=0, description="m, a farther detection is refused")
    body_frame: str = Field("drone", description="the frame of the scans (the drone's body)")
    restart_after: float = Field(2.0, gt=0, description="s behind the newest: a restarted clock")


def check_returns(source: str, points, max_range: float) -> tuple[np.ndarray, Fault | None]:
    """(R, 3) m float64 returns, those not finite or beyond ``max_range`` set to NaN (no
    return); the fault when ``points`` is not ``(R, 3)`` numbers or has more than
    :data:`~nasfm.deploy.rosmsg.MAX_POINTS` rows."""
    try:
        pts = np.array(points, dtype=np.float64)
    except (TypeError, ValueError):
        pts = np.zeros((0, 0))
    if pts.ndim != 2 or pts.shape[1] != 3:
        return np.zeros((0, 3)), Fault(f"{source}: not points", f"{source}: not (N, 3) points")
    if pts.shape[0] > MAX_POINTS:
        return np.zeros((0, 3)), Fault(
            f"{source}: too many", f"{source}: {pts.shape[0]} points, more than {MAX_POINTS}"
        )
    with np.errstate(invalid="ignore", over="ignore"):
        far = ~(np.linalg.norm(pts, axis=1) <= max_range)  # NaN and inf too
    pts[far] = np.nan
    return pts, None


def check_detections(
    source: str, positions, max_distance: float
) -> tuple[np.ndarray, Fault | None]:
    """(N, 2) m float64 ground positions, or the fault that refuses them all (not numbers, not
    finite, beyond ``max_distance`` from the origin, more than ``MAX_POINTS``)."""
    try:
        xy = np.array(positions, dtype=np.float64)
    except (TypeError, ValueError):
        xy = np.zeros((0, 0))
    if xy.size == 0 and xy.ndim <= 2:
        return np.zeros((0, 2)), None
    if xy.ndim != 2 or xy.shape[1] != 2:
        return np.zeros((0, 2)), Fault(f"{source}: not points", f"{source}: not (N, 2) points")
    if xy.shape[0] > MAX_POINTS:
        return np.zeros((0, 2)), Fault(
            f"{source}: too many", f"{source}: {xy.shape[0]} people, more than {MAX_POINTS}"
        )
    bad = ~np.isfinite(xy).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        return np.zeros((0, 2)), Fault(
            f"{source}: not finite", f"{source}: person {i} at {_fmt(xy[i])} is not finite"
        )
    far = np.hypot(xy[:, 0], xy[:, 1]) > max_distance
    if far.any():
        i = int(np.argmax(far))
        return np.zeros((0, 2)), Fault(
            f"{source}: out of range",
            f"{source}: person {i} at {_fmt(xy[i])} is beyond {max_distance:g} m from zero",
        )
    return xy, None


class SensedInputs:
    """The local memory and the people's tracks of one drone (see the module docstring).

    Args:
        sensing: the memory's, the tracker's and the detector's parameters (the simulator's:
            ``SensingParams().memory``, ``.tracker``, ``.detector``).
        scan: obstacles from range returns (False: the caller keeps the map).
        people: bots from detections (False: the caller keeps their odometry).
        params: the checks' settings.
    """

    def __init__(self, sensing: SensingParams | None = None, scan: bool = True,
                 people: bool = True, params: SensedParams | None = None) -> None:  # fmt: skip
        self.sensing = sensing or SensingParams()
        self.params = params or SensedParams()
        self.names = (*(("scan",) if scan else ()), *(("people",) if people else ()))
        self.max_ages = np.array([self.params.scan_max_age if n == "scan" else
                                  self.params.people_max_age for n in self.names])  # fmt: skip
        self.reset()

    def reset(self) -> None:
        """Forget every scan and detection."""
        self.memory = map_initial(self.sensing.memory, 1)
        self._solids = map_solids(self.sensing.memory, self.memory)
        self.tracks = tracker_initial(self.sensing.tracker, 1)
        self._order = {n: StampOrder(n, self.params.restart_after) for n in self.names}
        self._stamps = dict.fromkeys(self.names, math.nan)

    @property
    def stamps(self) -> np.ndarray:
        """s, the last accepted stamp of each input of :attr:`names` (NaN: none yet)."""
        return np.array([self._stamps[n] for n in self.names])

    def _accept(self, name: str, stamp, frame, expected) -> tuple[float, Fault | None]:
        t, fault = check_stamp(name, stamp)
        fault = fault or check_frame(name, frame, expected)
        if fault is None:
            fault, _ = self._order[name].check(t)
        return t, fault

    def observe_scan(self, stamp, points, drone_pos, yaw: float = 0.0,
                     frame: str | None = None) -> Fault | None:  # fmt: skip
        """A scan's returns (R, 3) m in the body frame at ``stamp`` s, seen from the drone at
        ``drone_pos`` (3,) m (odometry frame) with heading ``yaw`` rad.

        Returns:
            None, or the :class:`~nasfm.deploy.guard.Fault` that refused the message.
        """
        t, fault = self._accept("scan", stamp, frame, self.params.body_frame)
        pts, bad = check_returns("scan", points, self.params.max_range)
        fault = fault or bad
        if fault is not None:
            return fault
        pos = np.asarray(drone_pos, dtype=np.float64).reshape(1, 3)
        rot = yaw_rotation(np.array([float(yaw)]))
        self.memory = map_update(self.sensing.memory, self.memory, pts[None], pos, rot, [t])
        self._solids = map_solids(self.sensing.memory, self.memory)  # (changes with a scan)
        self._stamps["scan"] = t
        return None

    def observe_people(self, stamp, positions, drone_pos, frame: str | None = None,
                       expected: str | None = None) -> Fault | None:  # fmt: skip
        """People detected at ground ``positions`` (N, 2) m (odometry frame) at ``stamp`` s,
        by a camera on the drone at ``drone_pos`` (3,) m; ``expected``: their frame's name.

        Returns:
            None, or the :class:`~nasfm.deploy.guard.Fault` that refused the message.
        """
        t, fault = self._accept("people", stamp, frame, expected)
        xy, bad = check_detections("people", positions, self.params.max_distance)
        fault = fault or bad
        if fault is not None:
            return fault
        last = self._stamps["people"]
        dt = 0.0 if math.isnan(last) else t - last
        r = np.hypot(*(xy - np.asarray(drone_pos, dtype=np.float64)[:2]).T)
        frame_ = Detections(xy[None], self.sensing.detector.sigma_at(r)[None],
                            np.ones((1, len(xy)), dtype=bool), np.full((1, len(xy)), -1),
                            np.zeros((1, 0), dtype=bool), np.zeros((1, 0)))  # fmt: skip
        self.tracks = track_step(self.sensing.tracker, self.tracks, frame_, dt)
        self._stamps["people"] = t
        return None

    def world(self, world: WorldBatch, now: float) -> WorldBatch:
        """``world`` (B = 1, the observed one) as sensed: the memory's cells its obstacles
        (with a scan), the companion and the confirmed tracks, predicted to ``now`` s, its
        people (with detections)."""
        solids = self._solids if "scan" in self.names else None
        people = None
        if "people" in self.names:
            ahead = 0.0 if math.isnan(self._stamps["people"]) else now - self._stamps["people"]
            pos, vel, mask = with_companion(self.tracks, world.people_pos[:, 0],
                                            world.people_vel[:, 0], COMPANION_EXCLUDE)  # fmt: skip
            pos[:, 1:] += vel[:, 1:] * max(ahead, 0.0)
            people = (pos, vel, mask)
        return sensed_world(world, solids, people)
