"""Evaluate stage: the paper's table in closed loop on the simulator."""

# A new stage folder rather than more of `replay/`: evaluation composes the simulator, the replay's
# per-method stacks (`replay.methods`, so a method means the same in both), the metrics, the figures
# and the Rerun viewer files, and it schedules its unit of work, one episode = (resolved config,
# scenario, trial, method, seed), over a process pool with resume. `replay/` must not import viz;
# this stage writes `.rrd` files (only `evaluate.rrd` imports Rerun).

from typing import TYPE_CHECKING

from vilam_viz.lazy import lazy_exports

if TYPE_CHECKING:
    from vilam_viz.evaluate.config import EvaluateConfig
    from vilam_viz.evaluate.episode import EpisodeSpec, MethodStacks, run_episode
    from vilam_viz.evaluate.schedule import EvalSummary, plan_episodes, run_evaluation

__all__ = [
    "EpisodeSpec",
    "EvalSummary",
    "EvaluateConfig",
    "MethodStacks",
    "plan_episodes",
    "run_episode",
    "run_evaluation",
]

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        **dict.fromkeys(("EvaluateConfig",), f"{__name__}.config"),
        **dict.fromkeys(("EpisodeSpec", "MethodStacks", "run_episode"), f"{__name__}.episode"),
        **dict.fromkeys(("EvalSummary", "plan_episodes", "run_evaluation"), f"{__name__}.schedule"),
    },
)
