"""The simulated quadrotor: PyFlyt's QuadX flown by world-frame velocity setpoints.

PX4 offboard control takes (vx, vy, vz, yaw_rate); PyFlyt's flight mode 6 takes
the setpoint in the order (vx, vy, yaw_rate, vz) and holds vertical *velocity*
only, so height sags under load or in a plume. :class:`AltitudeHold` is registered
as a PyFlyt controller on top of mode 6: it integrates the commanded vz into a
height reference and closes a PI loop on it, so zero vz means "hold this height".

Airframe: PyFlyt's Crazyflie-2 dynamics (mass 27 g, tuned attitude and velocity
loops) with the body drag area raised from 4e-4 m² to ``drag_area_m2`` (default
2.4e-3 m², CdA = 7.2e-3 m² with PyFlyt's Cd = 3): the drag-to-mass ratio of a
small indoor quadrotor with prop guards. The stock model barely notices a 6 m/s
jet (≈ 7 cm of drift at 1.5 m/s); with this drag the same jet pushes it by more
than half a metre, as a real fan pushes a small drone. The collision envelope used
for crash detection is a sphere of ``RobotSpec.radius_m`` (an Iris-class 0.5 m
airframe), independent of the small physical body. See docs/simulator.md.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from dfm2._checks import check_number_fields

MODEL_NAME = "dfm2quad"


@dataclass(frozen=True)
class QuadrotorConfig:
    """Physical and control constants of the simulated quadrotor (documented once,
    never tuned per method).

    drag_area_m2: frontal area of PyFlyt's body drag model (all three axes).
    control_hz: PyFlyt control loop rate (physics runs at 240 Hz).
    altitude_kp, altitude_ki: PI gains of the outer height hold [1/s, 1/s²].
    z_velocity_kp, z_velocity_ki: PyFlyt's inner vertical-velocity loop (stock 2.0,
        0.5). The stock integral winds up to hover thrust in ≈ 7 s, during which the
        drone tracks vz with a ≈ 0.15 m/s lag; 4.0 / 6.0 hold height within a few cm.
    max_climb_mps: limit of the vertical velocity the height loop may command.
    """

    drag_area_m2: float = 2.4e-3
    control_hz: int = 120
    altitude_kp: float = 4.0
    altitude_ki: float = 2.0
    z_velocity_kp: float = 4.0
    z_velocity_ki: float = 6.0
    max_climb_mps: float = 1.0

    def __post_init__(self) -> None:
        gains = ("altitude_kp", "altitude_ki", "z_velocity_kp", "z_velocity_ki")
        check_number_fields(self, ("drag_area_m2", *gains))
        check_number_fields(self, ("max_climb_mps",), strict=True)


class AltitudeHold:
    """Outer height loop on PyFlyt mode 6 (registered as PyFlyt controller id 8).

    Setpoint in: (vx, vy, yaw_rate, vz) world frame; out: the same with vz replaced
    by vz + kp·e + ki·∫e, e = z_ref − z, where z_ref integrates the commanded vz.
    Implements PyFlyt's ControlClass protocol (``reset``, ``step``).
    """

    def __init__(self, control_period_s: float, config: QuadrotorConfig) -> None:
        self.dt = control_period_s
        self.cfg = config
        self.reset()

    def reset(self) -> None:
        """Forget the height reference; the next step latches the current height."""
        self.z_ref: float | None = None
        self.integral = 0.0

    def step(self, state: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
        """PyFlyt state (4, 3) [ang_vel, ang_pos, lin_vel, lin_pos] → mode-6 setpoint."""
        z = float(state[3, 2])
        vz_cmd = float(setpoint[3])
        if self.z_ref is None:
            self.z_ref = z
        self.z_ref += vz_cmd * self.dt
        err = self.z_ref - z
        self.integral = float(np.clip(self.integral + err * self.dt, -0.5, 0.5))
        vz = vz_cmd + self.cfg.altitude_kp * err + self.cfg.altitude_ki * self.integral
        vz = float(np.clip(vz, -self.cfg.max_climb_mps, self.cfg.max_climb_mps))
        return np.array([setpoint[0], setpoint[1], setpoint[2], vz])


@lru_cache(maxsize=8)
def model_dir(config: QuadrotorConfig) -> str:
    """A PyFlyt model directory holding the ``dfm2quad`` airframe for ``config``.

    The URDF and mesh are PyFlyt's own Crazyflie files, copied at run time from
    the installed package; only the parameter YAML differs.
    """
    import PyFlyt
    import yaml

    src = Path(PyFlyt.__file__).resolve().parent / "models" / "vehicles" / "cf2x"
    root = Path(tempfile.mkdtemp(prefix="dfm2-pyflyt-"))
    dst = root / MODEL_NAME
    dst.mkdir()
    shutil.copy(src / "cf2x.urdf", dst / f"{MODEL_NAME}.urdf")
    shutil.copy(src / "cf2.dae", dst / "cf2.dae")
    params = yaml.safe_load((src / "cf2x.yaml").read_text())
    params["drag_params"]["drag_area_xyz"] = float(config.drag_area_m2)
    params["control_params"]["z_vel"]["kp"] = float(config.z_velocity_kp)
    params["control_params"]["z_vel"]["ki"] = float(config.z_velocity_ki)
    (dst / f"{MODEL_NAME}.yaml").write_text(yaml.safe_dump(params))
    return str(root)
