"""The robot's kinematic limits and footprint, shared by the simulator and the planner."""

# Defaults are a Clearpath Husky A200 (husky_control's controller config): |v| <= 1.0 m/s, |w| <=
# 2.0 rad/s, linear acceleration 3.0 m/s^2, angular acceleration 6.0 rad/s^2, footprint 0.99 x 0.67
# m.

from __future__ import annotations

from pydantic import Field

from vilam_viz.config import StrictModel


class RobotConfig(StrictModel):
    """Unicycle limits and rectangular footprint (centred on the robot origin)."""

    v_max: float = Field(1.0, gt=0, description="maximum forward speed, m/s")
    v_min: float = Field(0.0, le=0, description="minimum (reverse) speed, m/s; 0 forbids reversing")
    w_max: float = Field(2.0, gt=0, description="maximum |yaw rate|, rad/s")
    a_max: float = Field(3.0, gt=0, description="maximum |linear acceleration|, m/s^2")
    alpha_max: float = Field(6.0, gt=0, description="maximum |angular acceleration|, rad/s^2")
    length: float = Field(0.99, gt=0, description="footprint length along x, m")
    width: float = Field(0.67, gt=0, description="footprint width along y, m")

    @property
    def radius(self) -> float:
        """Radius of the circle circumscribing the footprint, m."""
        return float(0.5 * (self.length**2 + self.width**2) ** 0.5)
