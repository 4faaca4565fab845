"""ASFM parameters (SPEC §11): validated, loaded from and saved to YAML."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import Field, model_validator

from ...config import A_MAX, FeatureParams, Frozen
from ...io_utils import atomic_write_text
from ...loaders import InputError, load_yaml, read_text, validate
from ...perception.online import PredictorParams

# ----------------------------------------------------------------------------- parameters


class ASFMParams(Frozen):
    """Every parameter of the ASFM controller (SPEC §11, thesis 3.4); see the module notes.

    The parts marked (ours) go beyond the thesis; each can be switched off (``alt_heights=()``,
    ``path_clearance=0``, ``detour_radius=0``, ``u0_body=0``, ``brake_gain=0``) to fly the plain
    thesis model.
    """

    # goal attraction (eq. 3.22)
    k: float = Field(2.0, gt=0, description="relaxation gain of each goal force, 1/s")
    v_gain: float = Field(
        2.0, gt=0, description="desired speed per metre to the target (v0 = v_gain * dist), 1/s"
    )
    # target point (ours)
    target_distance: float = Field(
        1.2, gt=0, description="distance from the companion's centre point to the target, m"
    )
    target_ahead: float = Field(
        0.0, description="target offset along the walking direction (+ ahead), m"
    )
    cruise_height: float = Field(2.2, gt=0, description="target height, m")
    centre_height: float = Field(1.2, ge=0, description="height of a person's centre point, m")
    min_lateral: float = Field(
        0.6,
        ge=0,
        description="least horizontal offset of a target from the companion (never over the "
        "head), m",
    )
    heading_min_speed: float = Field(
        0.2, ge=0, description="below this walking speed the companion's heading is held, m/s"
    )
    side_hysteresis: float = Field(
        0.3, ge=0, description="lateral distance past the companion before the side changes, m"
    )
    bounds_margin: float = Field(
        0.5, ge=0, description="target heights stay this far below the top of the bounds, m"
    )
    # target choice among obstacles (ours)
    alt_heights: tuple[float, ...] = Field(
        (1.5, 3.0),
        description="other target heights to try, in order, when the cruise target is blocked, m",
    )
    clearance: float = Field(
        0.5, ge=0, description="least obstacle clearance of a usable target point, m"
    )
    path_clearance: float = Field(
        0.35,
        ge=0,
        description="least clearance along the way to a usable target (0 = unchecked), m",
    )
    # detour round the companion (ours)
    detour_radius: float = Field(
        0.9,
        ge=0,
        description="a way to the target passing closer than this to the companion's axis, "
        "below its head, goes round it instead (0 = never), m",
    )
    detour_step_deg: float = Field(
        45.0, gt=0, lt=180, description="least bearing step of the detour, deg"
    )
    # object repulsion (eq. 3.23-3.24)
    u0: float = Field(3.0, ge=0, description="object potential strength U0, m²/s²")
    c: float = Field(0.4, gt=0, description="object potential range c, m")
    sensing_range: float = Field(5.0, gt=0, description="obstacles farther are ignored, m")
    # people's bodies as solid objects (ours)
    u0_body: float = Field(10.0, ge=0, description="body potential strength, m²/s²")
    c_body: float = Field(0.085, gt=0, description="body potential range, m")
    body_radius: float = Field(0.3, gt=0, description="radius of a person's body cylinder, m")
    # person repulsion (eq. 3.25-3.28)
    a: float = Field(2.0, ge=0, description="person repulsion strength A, m/s² per unit psi")
    b: float = Field(0.3, gt=0, description="person repulsion range B, m")
    d_r: float = Field(0.81, description="person repulsion offset d_R, m")
    lam: float = Field(0.25, ge=0, le=1, description="anisotropy lambda (1 = isotropic)")
    xi: float = Field(0.25, ge=0, description="anisotropic height weight xi")
    h: float = Field(1.8, ge=0, description="a person's height (in psi, and its body), m")
    # speed zones (eq. 3.31)
    mu_safety: float = Field(0.9, gt=0, description="safety zone: d / omega up to this, m")
    mu_social: float = Field(2.5, gt=0, description="cruise zone: d / omega up to this, m")
    v_safety: float = Field(1.0, gt=0, description="speed cap in the safety zone, m/s")
    v_cruise: float = Field(1.5, gt=0, description="speed cap in the cruise zone, m/s")
    v_free: float = Field(3.0, gt=0, description="speed cap elsewhere, m/s")
    # braking before obstacles (ours)
    brake_gain: float = Field(
        2.0,
        ge=0,
        description="approach speed allowed per metre of clearance to the nearest obstacle "
        "(0 = no braking), 1/s",
    )
    brake_distance: float = Field(
        0.35, ge=0, description="clearance at which the allowed approach speed is zero, m"
    )
    # output
    a_max: float = Field(A_MAX, gt=0, description="largest command per axis (scaled), m/s²")
    # path prediction (thesis 3.4.1)
    predictor: PredictorParams = PredictorParams()

    @model_validator(mode="after")
    def _check(self) -> ASFMParams:
        if not self.mu_safety < self.mu_social:
            raise ValueError(
                f"mu_safety: must be below mu_social ({self.mu_safety} >= {self.mu_social} m)"
            )
        if not self.v_safety <= self.v_cruise <= self.v_free:
            raise ValueError(
                "v_safety: the zone speeds must satisfy v_safety <= v_cruise <= v_free, got "
                f"{self.v_safety}, {self.v_cruise}, {self.v_free} m/s"
            )
        return self

    def lateral_offset(self, height: np.ndarray | float) -> np.ndarray:
        """Horizontal distance of a target at ``height`` (m) from the walking line, m.

        Chosen so that the target lies ``target_distance`` from the centre point, but at least
        ``min_lateral`` (then the target lies farther than ``target_distance``).
        """
        dz = np.asarray(height, dtype=np.float64) - self.centre_height
        lat = np.sqrt(np.maximum(self.target_distance**2 - dz**2 - self.target_ahead**2, 0.0))
        return np.maximum(lat, self.min_lateral)

    @property
    def object_features(self) -> FeatureParams:
        """``-grad(U0 exp(-d / c))`` as the exponential force of :mod:`nasfm.features`."""
        return FeatureParams(
            a_obstacle=self.u0 / self.c,
            b_obstacle=self.c,
            d_obstacle=0.0,
            sensing_range=self.sensing_range,
        )


#: Largest parameter file read, bytes.
MAX_PARAMS_BYTES = 100_000


class ASFMParamsError(InputError):
    """A malformed ASFM parameter file: ``"<file>: <field>: <reason>"`` on one line."""


def parse_params(data: Any, source: str = "<memory>") -> ASFMParams:
    """Validate a mapping (parsed YAML) as :class:`ASFMParams` (empty: the defaults).

    Raises:
        ASFMParamsError: ``"<source>: <field>: <reason>"``.
    """
    return validate(ASFMParams, data, source, ASFMParamsError, empty_ok=True)


def load_params(path: str | os.PathLike[str]) -> ASFMParams:
    """Read ASFM parameters from a YAML file; missing fields keep their defaults.

    Raises:
        ASFMParamsError: one line naming the file, the field and the reason.
    """
    path = Path(path)
    text = read_text(path, MAX_PARAMS_BYTES, ASFMParamsError)  # binary, encoding, size
    data = load_yaml(text, str(path), ASFMParamsError)  # aliases, duplicate keys
    return parse_params(data, str(path))


def dump_params(params: ASFMParams, comment: str | None = None) -> str:
    """The YAML text of a parameter set (every field; round-trips exactly).

    Args:
        params: the parameters.
        comment: extra lines for the header (e.g. how they were tuned), each written as a
            YAML comment.
    """
    head = ["ASFM controller parameters (nasfm.control.asfm.ASFMParams; SPEC §11)"]
    if comment:
        head += comment.splitlines()
    text = "".join(f"# {line}".rstrip() + "\n" for line in head)
    data = params.model_dump(mode="python")
    data["alt_heights"] = list(data["alt_heights"])
    return text + yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


def save_params(
    params: ASFMParams, path: str | os.PathLike[str], comment: str | None = None
) -> None:
    """Write a parameter set as YAML, atomically (see :func:`dump_params`)."""
    atomic_write_text(path, dump_params(params, comment))
