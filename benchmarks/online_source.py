"""Does the on-the-fly crop source keep up with training? (``data.source: online``)

    python benchmarks/online_source.py [--config configs/model/cpu.yaml] [--obj-ids 10,5]
                                       [--sheets-per-render 1,4] [--repeats 3]
                                       [--out benchmarks/results/online_source.json]

In one run on a quiet machine (nothing else heavy running), ``--repeats`` rounds, each
measuring, per object and per ``--sheets-per-render`` value:

1. Consumer: crops per second one training step of the config consumes (forward,
   backward, Adam; the batch already in memory, 2 torch threads): 6 steps (2 warm-up
   steps before the first round).
2. Source, right after, for the object at the ``--sheets-per-render`` value
   (``data.online.sheets_per_render``; 1, one pyrender call per sheet, is the baseline;
   default: the config's value): crops per second of :class:`model.online.OnlineCrops`
   delivered by a DataLoader with one worker process (``data.workers: 1``), batches of the
   config's size, 12 batches after the worker's start-up and first batch (a new worker
   every round, so that no idle worker renders ahead while the consumer is timed).
3. The ratio of the two (the issue's bar: >= 5).

Reported: the medians over the rounds. This machine's speed drifts by up to 1.5x within
minutes; a round's ratio compares figures taken seconds apart.

The background source is ``textures`` (no dataset is needed); the built-in objects'
models are used.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import torch  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402

from datagen.objects import sets  # noqa: E402
from evaluation.bop.atomic import write_text  # noqa: E402
from model import losses as L  # noqa: E402
from model.config import load_config  # noqa: E402
from model.nets import PrimA6D, normalize  # noqa: E402
from model.online import OnlineCrops  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def source_rate(obj_id: int, cfg, sheets: int) -> float:
    """Crops/s from a new worker process, after its start-up."""
    data = cfg.data.model_copy(update={"workers": 1, "online": cfg.data.online.model_copy(
        update={"backgrounds": ["textures"], "sheets_per_render": sheets})})
    crops = OnlineCrops(sets.builtin_root(), "train_pbr", obj_id, data, seed=0)
    it = iter(DataLoader(crops, batch_size=cfg.train.batch_size, num_workers=1, prefetch_factor=2))
    next(it)  # worker start-up, first sheets
    t0, n = time.perf_counter(), 0
    for _ in range(12):
        n += len(next(it)["crop"])
    rate = n / (time.perf_counter() - t0)
    del it
    return rate


def consumer(cfg):
    """A function timing 6 training steps of the config's network (batch in memory):
    crops/s."""
    torch.set_num_threads(2)
    torch.manual_seed(0)
    nc, tc = cfg.net, cfg.train
    net = PrimA6D.from_config(nc.model_dump())
    opt = torch.optim.Adam(net.parameters(), lr=tc.lr)
    B, S = tc.batch_size, cfg.data.crop_size
    x, prims = torch.rand(B, 3, S, S), torch.rand(B, 3, 3, 64, 64)
    kp = torch.rand(B, 3, 14, 2) * 64

    def step() -> None:
        out = net(normalize(x), prims if tc.teacher_forcing > 0 else None)
        l_rec, _ = L.reconstruction_loss(out["primitives"], prims)
        l_kp, _ = L.keypoint_nll(out["keypoints"], out["log_sigma"], kp, scale=tc.kp_scale, beta=tc.kp_beta)
        opt.zero_grad(set_to_none=True)
        (tc.lambda_rec * l_rec + tc.lambda_kp * l_kp).backward()
        opt.step()

    for _ in range(2):
        step()

    def rate() -> float:
        t0 = time.perf_counter()
        for _ in range(6):
            step()
        return 6 * B / (time.perf_counter() - t0)

    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=REPO / "configs" / "model" / "cpu.yaml")
    ap.add_argument("--obj-ids", default="10,5")
    ap.add_argument("--sheets-per-render", default=None, help="comma-separated; default: the config's")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "online_source.json")
    a = ap.parse_args()
    cfg = load_config(a.config)
    sheets = [cfg.data.online.sheets_per_render] if a.sheets_per_render is None else \
        [int(v) for v in a.sheets_per_render.split(",")]
    objs = [int(v) for v in a.obj_ids.split(",")]
    print(f"config {a.config.name}: batch {cfg.train.batch_size}, width {cfg.net.width}, "
          f"camera {cfg.data.online.width}x{cfg.data.online.height} fx {cfg.data.online.fx}, "
          f"distance {list(cfg.data.online.distance)} mm, supersample {cfg.data.online.supersample}; "
          f"{os.cpu_count()} CPUs; {a.repeats} rounds")
    train = consumer(cfg)
    runs: dict = {(o, n): ([], []) for o in objs for n in sheets}
    for r in range(a.repeats):
        for (o, n), (src, con) in runs.items():
            con.append(train())
            src.append(source_rate(o, cfg, n))
        print(f"round {r + 1}: object/sheets per render: source / training crops/s " +
              ", ".join(f"{o}/{n}: {src[-1]:.0f} / {con[-1]:.0f}" for (o, n), (src, con) in runs.items()), flush=True)
    rows = []
    print(f"{'object':>6} {'sheets/render':>13} {'source crops/s':>15} {'training crops/s':>17} {'ratio':>6}")
    for (o, n), (src, con) in runs.items():
        ratio = statistics.median(s_ / c_ for s_, c_ in zip(src, con, strict=True))
        rows.append({"obj_id": o, "sheets_per_render": n, "source_crops_per_s": src,
                     "training_crops_per_s": con, "median_ratio": ratio})
        print(f"{o:>6} {n:>13} {statistics.median(src):>15.0f} {statistics.median(con):>17.0f} {ratio:>6.1f}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(a.out, json.dumps({"config": str(a.config), "cpus": os.cpu_count(), "rows": rows}, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
