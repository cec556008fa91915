"""A resumable, distributed batch sampler: the data order is a pure function of (seed, step).

Each epoch's order is :class:`torch.utils.data.DistributedSampler`'s (shuffled with
``seed + epoch``, padded so every rank gets the same count, rank ``r`` takes every
``world``-th index). Epochs are concatenated into one endless stream per rank, cut into
micro-batches of ``batch_size``; starting at optimizer step ``s`` simply skips the first
``s · grad_accum`` micro-batches, so a resumed run reads exactly the batches it would have
read without stopping.
"""
from __future__ import annotations

from typing import Iterator

from torch.utils.data import DistributedSampler, Sampler


class ResumableBatchSampler(Sampler[list[int]]):
    def __init__(self, dataset_len: int, batch_size: int, *, seed: int, rank: int = 0, world_size: int = 1,
                 start_batch: int = 0) -> None:
        if dataset_len < 1:
            raise ValueError(f"dataset has {dataset_len} samples; need at least 1")
        self.n, self.batch_size, self.seed = dataset_len, batch_size, seed
        self.rank, self.world_size, self.start_batch = rank, world_size, start_batch

    def epoch_order(self, epoch: int) -> list[int]:
        ds = DistributedSampler(range(self.n), num_replicas=self.world_size, rank=self.rank, shuffle=True,
                                seed=self.seed, drop_last=False)
        ds.set_epoch(epoch)
        return list(iter(ds))

    def __iter__(self) -> Iterator[list[int]]:
        per_epoch = len(self.epoch_order(0))
        pos = self.start_batch * self.batch_size  # index into the endless stream
        epoch, offset = divmod(pos, per_epoch)
        order = self.epoch_order(epoch)
        batch: list[int] = []
        while True:
            if offset == per_epoch:
                epoch, offset = epoch + 1, 0
                order = self.epoch_order(epoch)
            batch.append(order[offset])
            offset += 1
            if len(batch) == self.batch_size:
                yield batch
                batch = []

    def __len__(self) -> int:  # endless; DataLoader only needs it for len(loader)
        return 2**62


__all__ = ["ResumableBatchSampler"]
