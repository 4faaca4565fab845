"""The world a controller sees when the drone senses it on board (``--sensing ...+seen``).

:class:`Onboard` keeps the on-board perception of one batched rollout and, each control step,
turns the world as measured (the drone's own estimate, :mod:`nasfm.sim.sensing`) into the
*sensed world*, a :class:`~nasfm.sim.state.WorldBatch` of the same layout, so that every
controller (the expert, ASFM, a learned policy) plans on it unchanged:

* **obstacles** (``SensingParams.obstacles = range``): when the range sensor is due
  (:func:`~nasfm.sim.range_sensor.scan_due`), it scans from the drone's true pose against the
  true world; its body-frame returns go into the local memory at the pose the drone *estimates*
  (:mod:`nasfm.sim.local_map`), and the world's solids become the memory's cells (boxes in the
  odometry frame, the frame of the estimate; no bounds). The map is never read.
* **people** (``people = camera``): when the camera is due, the detector looks from the true
  pose (field of view, occlusion by the true obstacles, misses, false positives) and places its
  detections from the estimate; the tracker follows them every step. Person 0 stays the
  companion, by its own tag fix measured from the drone (the measured world's person 0,
  ``people_frame = drone``); the confirmed tracks follow in slots ``1 .. max_tracks``, those
  within :data:`COMPANION_EXCLUDE` of the companion left out (the camera seeing the companion).
  The people's arrays (and the statics laid out per person) are resized to ``1 + max_tracks``.

The simulator's drones keep heading 0, so the body frame is the world's axes at the drone
(:func:`~nasfm.sim.range_sensor.yaw_rotation` of 0) for the sensor and the estimate alike.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..world.geometry import Solids
from .local_map import LocalMap, map_initial, map_solids, map_update_scan
from .people_detector import Detections, detect
from .range_sensor import RangeScan, scan_due, update_scan, yaw_rotation
from .sensing import ObstacleSource, PeopleSource, SensingParams
from .state import WorldBatch
from .tracker import TrackState, track_step, tracker_initial, with_companion

__all__ = ["COMPANION_EXCLUDE", "Onboard", "sensed_world", "with_people"]

#: m: a confirmed track this close to the companion's tag fix is the camera seeing the companion
COMPANION_EXCLUDE = 0.6

#: the statics laid out per person (B, P, ...), resized with the people
_PERSON_STATICS = ("people_mask", "people_speed", "bot_home", "bot_away", "tracked", "track")


def _people_changes(statics, pos, vel, mask) -> tuple[dict, dict]:
    """The statics and the state fields of :func:`with_people` (replaced by the caller)."""
    B, Q = np.shape(mask)
    resized = {}
    for name in _PERSON_STATICS:
        old = getattr(statics, name)
        resized[name] = np.zeros((B, Q, *old.shape[2:]), dtype=old.dtype)
    resized["people_mask"] = np.asarray(mask, dtype=bool)
    mask3 = resized["people_mask"][..., None]
    pos = np.where(mask3, pos, 0.0)
    state = {"people_pos": pos, "people_vel": np.where(mask3, vel, 0.0),
             "people_target": pos.copy()}  # fmt: skip
    return resized, state


def with_people(world: WorldBatch, pos, vel, mask) -> WorldBatch:
    """``world`` with other people: ``pos``/``vel`` (B, Q, 2), ``mask`` (B, Q); the arrays laid
    out per person are resized to ``Q`` (zero beyond the mask; no tracked walks)."""
    resized, state = _people_changes(world.statics, pos, vel, mask)
    return world.replace(statics=dataclasses.replace(world.statics, **resized), **state)


def sensed_world(world: WorldBatch, solids: Solids | None = None, people=None) -> WorldBatch:
    """``world`` (the drone as estimated) with its obstacles replaced by ``solids`` (e.g.
    :func:`~nasfm.sim.local_map.map_solids` of a memory) and its people by ``people`` =
    ``(pos, vel, mask)`` (e.g. :func:`~nasfm.sim.tracker.with_companion` of the tracks); None
    keeps that part. What a deployed controller fed by a scan and detected people is shown."""
    if solids is not None:
        world = world.replace(statics=dataclasses.replace(world.statics, solids=solids))
    return world if people is None else with_people(world, *people)


class Onboard:
    """The on-board perception of one batched rollout (stateful; see the module docstring).

    Attributes (the latest, for replays and tests): ``scan`` (a :class:`RangeScan`), ``memory``
    (a :class:`LocalMap`), ``frame`` (the detector's :class:`Detections`), ``tracks``.
    """

    def __init__(self, sensing: SensingParams, batch: int) -> None:
        self.sensing = sensing
        self.scan: RangeScan | None = None
        self.memory: LocalMap = map_initial(sensing.memory, batch)
        self._solids: Solids = map_solids(sensing.memory, self.memory)
        self.frame: Detections | None = None
        self.tracks: TrackState = tracker_initial(sensing.tracker, batch)

    def sense(self, truth: WorldBatch, measured: WorldBatch) -> WorldBatch:
        """The sensed world now: ``measured`` (the drone's estimate, the companion's fix) with
        its obstacles and people replaced as :attr:`sensing` says; ``truth`` is what the
        sensors look at."""
        s = self.sensing
        rot = yaw_rotation(np.zeros(truth.batch_size))
        statics, state = {}, {}  # what the sensed world replaces: one replace of each
        if s.obstacles is ObstacleSource.RANGE:
            due = scan_due(s.range_sensor, truth.step, truth.dt) | (self.scan is None)
            self.scan = update_scan(s.range_sensor, self.scan, truth.solids, truth.drone_pos, rot,
                                    truth.noise_key, truth.step, truth.dt)  # fmt: skip
            if due.any():  # the memory changes only with a scan
                self.memory = map_update_scan(s.memory, self.memory, self.scan.ranges,
                                              self.scan.directions, measured.drone_pos, rot,
                                              truth.time, due)  # fmt: skip
                self._solids = map_solids(s.memory, self.memory)
            statics["solids"] = self._solids
        if s.people is PeopleSource.CAMERA:
            fresh = scan_due(s.detector, truth.step, truth.dt)
            if self.frame is None:
                fresh = np.ones(truth.batch_size, dtype=bool)
            if fresh.any():  # a detector frame is taken only when due
                self.frame = detect(s.detector, truth.solids, truth.drone_pos, rot,
                                    truth.people_pos, truth.people_mask, truth.noise_key,
                                    truth.step, reference=measured.drone_pos)  # fmt: skip
            self.tracks = track_step(s.tracker, self.tracks, self.frame, truth.dt, fresh)
            fix, fix_vel = measured.people_pos[:, 0], measured.people_vel[:, 0]
            pos, vel, mask = with_companion(self.tracks, fix, fix_vel, COMPANION_EXCLUDE)
            resized, state = _people_changes(measured.statics, pos, vel, mask)
            statics.update(resized)
        if not statics:
            return measured
        return measured.replace(statics=dataclasses.replace(measured.statics, **statics), **state)
