"""The synthetic Husky world: the paper's four test scenarios as recordings and as a closed-loop
simulator."""

# Everything here is synthetic: the world, the people, the camera and LiDAR, and an expert driver
# that stands in for the human teleoperator.

from typing import TYPE_CHECKING

from vilam_viz.lazy import lazy_exports

if TYPE_CHECKING:
    from vilam_viz.sim.config import ScenarioConfig, load_scenario
    from vilam_viz.sim.env import SimEnv, StepInfo, TrialCache
    from vilam_viz.sim.generate import generate_recording, preview_sheet
    from vilam_viz.sim.world import World, build_world

__all__ = [
    "ScenarioConfig",
    "SimEnv",
    "StepInfo",
    "TrialCache",
    "World",
    "build_world",
    "generate_recording",
    "load_scenario",
    "preview_sheet",
]

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        **dict.fromkeys(("ScenarioConfig", "load_scenario"), f"{__name__}.config"),
        **dict.fromkeys(("SimEnv", "StepInfo", "TrialCache"), f"{__name__}.env"),
        **dict.fromkeys(("generate_recording", "preview_sheet"), f"{__name__}.generate"),
        **dict.fromkeys(("World", "build_world"), f"{__name__}.world"),
    },
)
