"""The open-loop driver: replay of recordings (`engine`, `run`) through the shared core
(`vilam_viz.core`), its run folder (`results`, `staging`), inputs statement and batches."""

from vilam_viz.replay.config import ReplayConfig

__all__ = ["ReplayConfig"]
