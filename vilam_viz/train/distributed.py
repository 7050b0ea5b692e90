"""torchrun support for training: the process group, each rank's share of a global batch, and the
collectives the loops need."""

# torchrun support for training: the process group (gloo on CPU, nccl on GPUs) set up from the
# environment torchrun gives (RANK, WORLD_SIZE, LOCAL_RANK), each rank's share of a global batch,
# and the collectives the training loops need. One process (no torchrun) is the default and touches
# none of `torch.distributed`.

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.distributed as dist

from vilam_viz.errors import TrainError

__all__ = ["Dist", "distributed"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Dist:
    """This process's place in the run: rank, world size and the device it trains on."""

    rank: int = 0
    world: int = 1
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def enabled(self) -> bool:
        """Whether more than one process trains."""
        return self.world > 1

    @property
    def main(self) -> bool:
        """Rank 0: the one that writes checkpoints, curves and the console."""
        return self.rank == 0

    def shard(self, idx: np.ndarray) -> np.ndarray:
        """This rank's part of a global batch (every world-th sample, from its rank)."""
        return idx[self.rank :: self.world]

    def barrier(self) -> None:
        """Wait for every rank (a no-op in one process)."""
        if self.enabled:
            dist.barrier()

    def sum(self, values: list[float]) -> list[float]:
        """Element-wise sum over ranks (float64)."""
        if not self.enabled:
            return values
        t = torch.tensor(values, dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return t.tolist()


@contextlib.contextmanager
def distributed() -> Iterator[Dist]:
    """The run's `Dist`: one process without torchrun; under torchrun the process group for
    the block (joined here when no one else has, left after)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        yield Dist()
        return
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available() and torch.cuda.device_count() > local
    device = torch.device(f"cuda:{local}") if cuda else torch.device("cpu")
    owns = not dist.is_initialized()
    if owns:
        if cuda:
            torch.cuda.set_device(device)
        try:
            dist.init_process_group("nccl" if cuda else "gloo")
        except (RuntimeError, ValueError) as err:
            raise TrainError(
                f"torchrun rank {rank}/{world}: cannot join the group ({err})"
            ) from err
    log.info("rank %d of %d on %s (%s)", rank, world, device, dist.get_backend())
    try:
        yield Dist(rank, world, device)
    finally:
        if owns and dist.is_initialized():
            dist.destroy_process_group()
