"""The drone phase of the step: one interface for every flight model.

A flight model turns the controller's command — an acceleration in the world
frame, m/s², shape ``(B, 3)`` — into the drone's motion over one control step
of ``dt`` seconds (1/30 s by default). It may run sub-steps of its own inside
``dt`` (a rigid-body quadrotor integrates at >= 200 Hz) and carry state of its
own (attitude, body rates, rotor speeds, inner-loop integrators) in its
:class:`FlightState` subclass. The people phase comes before it and the
contact phase after it; neither knows which flight model flies.

Contract of :meth:`FlightModel.integrate`:

* pure: never writes into ``state`` or ``command``; returns a new state;
* batched: every array has the batch axis ``B`` first; environment ``b`` is
  computed by the same code whatever batch it sits in (batch = single);
* environments where ``active`` is False are returned unchanged;
* ``state.acc`` of the result is the mean acceleration realised over the
  step, ``(vel_new - vel_old) / dt``, m/s² (what the episode records);
* deterministic: any randomness is counter-based on ``(key, step, ...)``.

After the contact phase has moved the drone out of an obstacle it calls
:meth:`FlightModel.after_contact` with the corrected position and velocity,
so a model with more state (e.g. rotor speeds) can keep it consistent.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable
from typing import ClassVar, TypeVar

import numpy as np

from ..._threads import threads_for
from ...config import Frozen

__all__ = [
    "FlightModel",
    "FlightState",
    "SubSteppedFlight",
    "batch_pos_vel",
    "run_kernel",
    "substeps",
]


@dataclasses.dataclass(frozen=True)
class FlightState:
    """The drone's state that every flight model has (world frame, z up).

    Subclasses add the arrays of their model; every field has the batch axis first.
    """

    pos: np.ndarray  # (B, 3) m
    vel: np.ndarray  # (B, 3) m/s
    acc: np.ndarray  # (B, 3) m/s², mean acceleration realised in the last step

    @property
    def batch_size(self) -> int:
        return self.pos.shape[0]

    def replace(self, **changes: np.ndarray) -> FlightState:
        return dataclasses.replace(self, **changes)

    def take(self, index) -> FlightState:
        """Select environments (int, slice or index array), keeping the subclass."""
        if isinstance(index, int | np.integer):
            index = [int(index)]
        fields = dataclasses.fields(self)
        return type(self)(**{f.name: getattr(self, f.name)[index] for f in fields})


class FlightModel(abc.ABC):
    """How the drone follows an acceleration command (see the module docstring)."""

    #: name used on the command line (``--flight NAME``) and in environment files
    name: ClassVar[str]
    #: the parameter set a model's ``params`` default to (None: a model without a vehicle)
    default_vehicle: ClassVar[Frozen | None] = None

    @abc.abstractmethod
    def initial(self, pos: np.ndarray, vel: np.ndarray) -> FlightState:
        """The state at the start of an episode.

        Args:
            pos: (B, 3) m, world frame.
            vel: (B, 3) m/s, world frame.
        """

    @abc.abstractmethod
    def integrate(
        self,
        state: FlightState,
        command: np.ndarray,
        dt: float,
        active: np.ndarray,
        wind: np.ndarray | None = None,
    ) -> FlightState:
        """Fly one control step.

        Args:
            state: the drone at time t.
            command: (B, 3) m/s², commanded acceleration, world frame (finite).
            dt: control step, s.
            active: (B,) bool, environments still running.
            wind: (B, 3) m/s, air velocity at the drone, world frame (None: still air).

        Returns:
            The drone at time t + dt, before contacts are resolved.
        """

    @property
    def response_time(self) -> float:
        """s, about how long the drone takes to follow a step of the command (63 %; 0: at
        once). A braking filter brakes that much earlier."""
        return 0.0

    def planner(self) -> FlightModel:
        """The model a planner (the expert) flies its sampled plans through: this one, unless a
        model says that a cheaper one plans as well (see :meth:`fly_plan`)."""
        return self

    def after_contact(self, state: FlightState, pos: np.ndarray, vel: np.ndarray) -> FlightState:
        """The state with the contact phase's corrected position and velocity."""
        return state.replace(pos=pos, vel=vel)

    def fly_plan(
        self,
        state: FlightState,
        plans: np.ndarray,
        hold: np.ndarray,
        smoothing: float,
        frames_per_knot: int,
        dt: float,
    ) -> np.ndarray:
        """Fly ``M`` candidate plans from ``state``: where the drone is after each knot.

        A plan is ``K`` piecewise-constant commands of ``frames_per_knot`` control steps each;
        every step the flown command is low-passed, ``a = smoothing a + (1 - smoothing) plan_k``
        from ``hold``, then flown with :meth:`integrate` (what a planner such as the expert
        samples). A model may override this with a fused kernel that gives the same numbers.

        Args:
            state: M drones (the state of each plan's start).
            plans: (M, K, 3) m/s², world frame.
            hold: (M, 3) m/s², the low-passed command before the first step.
            smoothing: in [0, 1), the weight of the previous command.
            frames_per_knot: control steps per knot (>= 1).
            dt: control step, s.

        Returns:
            (M, K, 3) m, the positions at the end of each knot.
        """
        M, K = plans.shape[:2]
        active = np.ones(M, dtype=bool)
        a = np.array(hold, dtype=np.float64)
        out = np.empty((M, K, 3))
        for k in range(K):
            for _ in range(frames_per_knot):
                a = smoothing * a + (1.0 - smoothing) * plans[:, k]
                state = self.integrate(state, a, dt, active)
            out[:, k] = state.pos
        return out


S = TypeVar("S", bound="FlightState")


class SubSteppedFlight(FlightModel):
    """A flight model whose numba kernel integrates ``substeps(dt)`` physics sub-steps.

    Args:
        sub_rate: sub-step rate, Hz (>= 200).
    """

    def __init__(self, sub_rate: float):
        if not sub_rate >= 200.0:
            raise ValueError(f"sub_rate = {sub_rate} Hz: use at least 200 Hz")
        self.sub_rate = float(sub_rate)

    def substeps(self, dt: float) -> int:
        """Number of sub-steps in a control step of ``dt`` seconds."""
        return substeps(dt, self.sub_rate)

    @abc.abstractmethod
    def kernel(self) -> tuple[Callable[..., None], tuple]:
        """The numba kernel of one control step and its parameters (see :func:`run_kernel`)."""

    def integrate(
        self,
        state: S,
        command: np.ndarray,
        dt: float,
        active: np.ndarray,
        wind: np.ndarray | None = None,
    ) -> S:
        """Fly one control step of :meth:`substeps` sub-steps (:meth:`FlightModel.integrate`)."""
        kernel, params = self.kernel()
        return run_kernel(kernel, state, command, dt, active, wind, self.substeps(dt), params)


def run_kernel(
    kernel: Callable[..., None],
    state: S,
    command: np.ndarray,
    dt: float,
    active: np.ndarray,
    wind: np.ndarray | None,
    n_sub: int,
    params: tuple = (),
) -> S:
    """One control step of a sub-stepped flight model's numba kernel, from ``state``'s fields.

    The kernel's arguments are, in order: every field of ``state`` (as declared), the
    command, the wind (zero if None), ``active``, ``dt``, ``n_sub``, ``params``, then one
    output array per field, of the same shapes. Returns the state those outputs hold.
    """
    f64 = np.float64
    names = [f.name for f in dataclasses.fields(state)]
    inputs = [np.ascontiguousarray(getattr(state, n), f64) for n in names]
    outputs = [np.empty_like(a) for a in inputs]
    if wind is None:
        wind = np.zeros((state.batch_size, 3))
    threads_for(state.batch_size)
    kernel(*inputs, np.ascontiguousarray(command, f64), np.ascontiguousarray(wind, f64),
           np.ascontiguousarray(active, np.bool_), float(dt), n_sub, *params, *outputs)  # fmt: skip
    return type(state)(**dict(zip(names, outputs, strict=True)))


def batch_pos_vel(pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fresh float64 ``(B, 3)`` copies of a start position (m) and velocity (m/s)."""
    pos = np.array(pos, dtype=np.float64, copy=True).reshape(-1, 3)
    vel = np.array(vel, dtype=np.float64, copy=True).reshape(-1, 3)
    return pos, vel


def substeps(dt: float, rate: float) -> int:
    """Physics sub-steps in a control step of ``dt`` s at (at least) ``rate`` Hz."""
    return max(1, math.ceil(dt * rate - 1e-9))
