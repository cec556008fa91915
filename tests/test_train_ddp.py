"""Two CPU processes (gloo): DDP training runs, ranks read different data, parameters stay identical."""
import os
import socket

import pandas as pd
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from spa_lite.model.encoder import build_encoder
from spa_lite.model.mae import MAEConfig, MAEModel
from spa_lite.train.config import TrainConfig
from spa_lite.train.loop import train
from spa_lite.train.synthetic import SyntheticRooms


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        torch.manual_seed(0)
        model = MAEModel(build_encoder("tiny", seed=0, img_size=32), MAEConfig(mask_ratio=0.75))
        init = {k: v.clone() for k, v in model.state_dict().items()}
        seen = []

        class Spy(SyntheticRooms):  # records which samples this rank reads
            def __getitem__(self, i):
                seen.append(i)
                return super().__getitem__(i)

        spy = Spy(scenes=4, views=2, size=32, seed=0)
        cfg = TrainConfig(steps=3, batch_size=1, lr=2e-3, ckpt_every=3, device="cpu")
        train(model, spy, cfg, out, run_config={"ddp": 2}, method="mae", progress=False)
        torch.save({"state": model.state_dict(), "init": init, "seen": seen}, os.path.join(out, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


@pytest.mark.timeout(240)
def test_two_process_ddp_stays_in_sync(tmp_path):
    out = str(tmp_path / "run")
    os.makedirs(out)
    mp.spawn(_worker, args=(2, _free_port(), out), nprocs=2, join=True)
    r0 = torch.load(os.path.join(out, "rank0.pt"), weights_only=False)
    r1 = torch.load(os.path.join(out, "rank1.pt"), weights_only=False)
    assert sorted(r0["seen"][:2] + r1["seen"][:2]) == [0, 1, 2, 3]  # one epoch, split between the ranks
    changed = 0
    for k, v in r0["state"].items():
        assert torch.equal(v, r1["state"][k]), k  # identical after all-reduced updates
        changed += not torch.equal(v, r0["init"][k])
    assert changed > 10  # and it did train
    ck = torch.load(os.path.join(out, "checkpoint.pt"), weights_only=False)
    assert ck["step"] == 3 and len(ck["rng"]) == 2  # rank 0 wrote one rng entry per rank
    assert list(pd.read_csv(os.path.join(out, "metrics.csv"))["step"]) == [1, 2, 3]
