"""Training: one PrimA6D++ pose network per object and one segmentation network per dataset.

Run folder (``--run RUN``)::

    RUN/run.json                  dataset, split, objects (id, diameter), config
    RUN/obj_OBJID/last.pt         checkpoint after the last finished epoch (resume)
    RUN/obj_OBJID/model.pt        final weights (the object is complete)
    RUN/obj_OBJID/log.csv         per-epoch losses, keypoint error (px), mean sigma per axis
    RUN/obj_OBJID/starts.json     the short starts' seeds and scores, the chosen seed (train.starts > 1)
    RUN/obj_OBJID/start_SEED/     a start's last.pt and log.csv while the starts run
    RUN/obj_OBJID/sigma_fit.json   the sigma head's fit on the frozen network (train.sigma_fit.crops > 0)
    RUN/obj_OBJID/calibration.json sigma_o calibrated on held-out renders (train.calibrate > 0)
    RUN/segnet/{last,model}.pt, log.csv

Every file is written to a temporary name and renamed, so a killed run resumes from the
last finished epoch. Multi-GPU (or multi-process CPU) training runs under ``torchrun``:
each process takes its share of every batch (DistributedSampler) and DistributedDataParallel
averages the gradients; only rank 0 writes.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import pickle
import shutil
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel as DDP
from torch.utils.data import DataLoader, DistributedSampler

from evaluation.bop import FormatError, atomic_path, write_json
from evaluation.bop.atomic import write_text
from prima6d_common.progress import ProgressCallback
from prima6d_common.tmpfiles import clean_stale

from . import losses as L
from .config import ModelConfig
from .data import CropDataset, SegDataset, load_augmenter, object_diameters
from .nets import Discriminator, PrimA6D, SegNet, load_weights, normalize

#: progress(task, done, total, metrics): called after every optimizer step.
Progress = ProgressCallback


class RunMismatchError(ValueError):
    """``--resume`` on a run folder made for another dataset or object set."""


def object_dir(run: Path, obj_id: int) -> Path:
    """``RUN/obj_OBJID``."""
    return Path(run) / f"obj_{obj_id:06d}"


# --------------------------------------------------------------------------- distributed

def _dist() -> tuple[int, int, int]:
    """(rank, world size, local rank); starts the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    rank = dist.get_rank() if dist.is_initialized() else 0
    return rank, world, int(os.environ.get("LOCAL_RANK", "0"))


def resolve_device(name: str = "auto", local_rank: int = 0) -> torch.device:
    """``auto``: the local GPU when CUDA is there, else the CPU."""
    if name == "auto":
        name = f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def _barrier() -> None:
    if dist.is_initialized():
        dist.barrier()


# --------------------------------------------------------------------------- checkpoints

def _save(obj: dict, path: Path) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint or weights file written by this module (CPU tensors)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: weights file not found")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except (RuntimeError, EOFError, ValueError, OSError, pickle.UnpicklingError, AttributeError) as e:
        raise FormatError(path, None, f"not a readable checkpoint ({type(e).__name__})") from None


def _unwrap(m: torch.nn.Module) -> torch.nn.Module:
    return m.module if isinstance(m, DDP) else m


def _finite(v: object) -> object:
    """JSON-safe copy: infinite floats (sigma_o = every axis) become null."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite(x) for x in v]
    return None if isinstance(v, float) and not np.isfinite(v) else v


def calibration_split(cfg: ModelConfig, split: str) -> str:
    """The split sigma_o is calibrated on: ``train.calibrate_split``, else the training split.

    Raises:
        ConfigError: ``calibrate_on: dataset`` on the split whose crops ``data.source``
            (dataset or mix) trains on: those are not held out.
    """
    from .calibrate import check_held_out

    tc = cfg.train
    cal = tc.calibrate_split or split
    if tc.calibrate > 0:
        check_held_out("train.calibrate_split", cal, split, cfg.data.source, tc.calibrate_on)
    return cal


def _write_log(path: Path, rows: list[dict[str, float]]) -> None:
    if not rows:
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))  # an older log lacks steps
    w.writeheader()
    w.writerows(rows)
    write_text(path, buf.getvalue())


def _read_log(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items() if v != ""} for r in csv.DictReader(f)]


def _restore(folder: Path, parts: dict[str, torch.nn.Module | torch.optim.Optimizer | None]
             ) -> tuple[int, list[dict[str, float]]]:
    """Load ``folder/last.pt`` into ``parts`` (None entries skipped); returns the first epoch
    to run and the log rows of the finished ones (0, [] without a checkpoint)."""
    last = folder / "last.pt"
    if not last.is_file():
        return 0, []
    ck = load_checkpoint(last)
    for key, part in parts.items():
        if part is not None:
            part.load_state_dict(ck[key])
    start = ck["epoch"] + 1
    return start, _read_log(folder / "log.csv")[:start]


def _broadcast(x: float, device: torch.device, world: int) -> float:
    """Rank 0's value of ``x`` on every rank (``x`` itself in a single process)."""
    if world == 1:
        return x
    t = torch.tensor([x], dtype=torch.float64, device=device)
    torch.distributed.broadcast(t, src=0)
    return float(t.item())


def _ddp(m: torch.nn.Module | None, device: torch.device, world: int) -> torch.nn.Module | None:
    """Wrap in DistributedDataParallel under torchrun (world > 1)."""
    if m is None or world == 1:
        return m
    return DDP(m, device_ids=[device.index] if device.type == "cuda" else None)


def _loader(ds: torch.utils.data.Dataset, batch: int, workers: int, seed: int, epoch: int, world: int,
            rank: int, shuffle: bool = True) -> DataLoader:
    if world > 1:
        sampler = DistributedSampler(ds, world, rank, shuffle=shuffle, seed=seed)
        sampler.set_epoch(epoch)
        return DataLoader(ds, batch_size=max(1, batch // world), sampler=sampler, num_workers=workers)
    g = torch.Generator().manual_seed(seed * 100003 + epoch)
    return DataLoader(ds, batch_size=batch, shuffle=shuffle, generator=g, num_workers=workers)


# --------------------------------------------------------------------------- run folder

def _comparable(v: object) -> object:
    """A run's config without the epoch counts and time budget: resuming may train longer."""
    if isinstance(v, dict) and "train" in v:
        v = {k: ({kk: vv for kk, vv in s.items() if kk not in ("epochs", "max_minutes")} if isinstance(s, dict)
                 else s)
             for k, s in v.items()}
    return v


def _diameters(dataset: Path, obj_ids: list[int]) -> dict[int, float]:
    """The models' diameters (mm); raises KeyError naming the ids models_info.json lacks."""
    diam = object_diameters(dataset)
    unknown = [o for o in obj_ids if o not in diam]
    if unknown:
        raise KeyError(f"{dataset}/models/models_info.json: unknown object id(s) {unknown}")
    return diam


def init_run(run: Path, dataset: Path, split: str, obj_ids: list[int], cfg: ModelConfig, resume: bool) -> dict:
    """Create ``run.json`` or, with ``resume``, check that it describes the same training."""
    run = Path(run)
    diam = _diameters(dataset, obj_ids)
    meta = {"dataset": str(Path(dataset).resolve()), "split": split,
            "objects": {str(o): {"diameter": diam[o]} for o in obj_ids},
            "config": json.loads(cfg.model_dump_json())}
    path = run / "run.json"
    if path.is_file():
        old = json.loads(path.read_text())
        if not resume:
            raise FileExistsError(f"{path}: a run is already there; pass --resume to continue it "
                                  f"or choose another --run")
        for key in ("dataset", "split", "objects", "config"):
            if _comparable(old.get(key)) != _comparable(meta[key]):
                raise RunMismatchError(f"{path}: field '{key}' differs from this command's; "
                                       f"use another --run for a different training")
        return old
    run.mkdir(parents=True, exist_ok=True)
    write_json(path, meta)
    return meta


# --------------------------------------------------------------------------- pose network

class CropSource:
    """The training batches of one object's pose network, from ``data.source``:

    - ``dataset``: :class:`model.data.CropDataset` of the split, shuffled each epoch;
    - ``online``: :class:`model.online.OnlineCrops`, ``data.online.epoch_size`` crops an epoch;
    - ``mix``: each batch ``round(mix x batch)`` online crops and the rest from the dataset
      (an epoch = one pass over the dataset).

    The online stream is one DataLoader for the whole run (its workers render ahead and
    live until the run ends); ``start`` (the first epoch to run) seeds it, so a resumed run
    sees new crops.
    """

    def __init__(self, dataset: Path, split: str, obj_id: int, cfg: ModelConfig, start: int, world: int,
                 rank: int, seed: int) -> None:
        tc, dc = cfg.train, cfg.data
        self.cfg, self.world, self.rank, self.seed = cfg, world, rank, seed
        batch = tc.batch_size
        self.n_online = {"dataset": 0, "online": batch, "mix": round(dc.mix * batch)}[dc.source]
        self.ds = None
        if self.n_online < batch:
            self.ds = CropDataset(dataset, split, obj_id, dc, train=True, seed=seed, max_samples=tc.max_samples)
        self._stream = None
        if self.n_online > 0:
            from .online import OnlineCrops
            crops = OnlineCrops(dataset, split, obj_id, dc, seed=seed * 1009 + rank, start=start)
            per_rank = max(1, self.n_online // world)
            self._stream = iter(DataLoader(crops, batch_size=per_rank, num_workers=dc.workers))
        if self.ds is not None:
            self.steps_per_epoch = len(_loader(self.ds, batch - self.n_online, 0, seed, 0, world, rank))
        else:
            self.steps_per_epoch = -(-dc.online.epoch_size // batch)

    def epoch(self, epoch: int):
        """The batches of one epoch: dicts of ``crop``, ``primitives``, ``keypoints``."""
        tc, dc = self.cfg.train, self.cfg.data
        if self.ds is None:
            for _ in range(self.steps_per_epoch):
                yield next(self._stream)
            return
        self.ds.set_epoch(epoch)
        for b in _loader(self.ds, tc.batch_size - self.n_online, dc.workers, self.seed, epoch, self.world, self.rank):
            if self._stream is not None:
                o = next(self._stream)
                b = {k: torch.cat([b[k], o[k]]) for k in ("crop", "primitives", "keypoints")}
            yield b


def _fit(dataset: Path, split: str, obj_id: int, cfg: ModelConfig, folder: Path, device: torch.device,
         seed: int, stop: float, task: str, progress: Progress | None) -> tuple[torch.nn.Module, list[dict], int]:
    """Train (or resume) the epochs in ``folder`` up to the fraction ``stop`` of the schedule
    (1 = the whole run: ``train.epochs`` steps or ``train.max_minutes``, whichever ends first).

    Returns:
        The network (unwrapped), the log rows of every finished epoch and their steps.
    """
    rank, world, _ = _dist()
    tc, nc = cfg.train, cfg.net
    torch.manual_seed(seed)
    net = PrimA6D.from_config(nc.model_dump()).to(device)
    if nc.weights is not None:
        load_weights(net, nc.weights)
    disc = Discriminator(width=nc.width).to(device) if tc.lambda_adv > 0 else None
    opt_g = torch.optim.Adam(net.parameters(), lr=tc.lr, betas=tc.betas, weight_decay=tc.weight_decay)
    opt_d = torch.optim.Adam(disc.parameters(), lr=tc.lr, betas=tc.betas) if disc is not None else None
    start, log = _restore(folder, {"model": net, "opt_g": opt_g, "disc": disc, "opt_d": opt_d})
    source = CropSource(dataset, split, obj_id, cfg, start, world, rank, seed)
    net, disc = _ddp(net, device, world), _ddp(disc, device, world)
    total = tc.epochs * source.steps_per_epoch
    budget = None if tc.max_minutes is None else 60.0 * tc.max_minutes  # s
    spent = sum(r["seconds"] for r in log)  # s of the finished epochs (a resumed run's too)
    done = sum(int(r.get("steps", source.steps_per_epoch)) for r in log)
    for epoch in range(start, tc.epochs):
        reached = done / total if budget is None else max(done / total, spent / budget)
        if _broadcast(reached, device, world) >= stop:
            break
        tf_rng = torch.Generator().manual_seed(seed * 7919 + epoch)
        net.train()
        sums: dict[str, float] = {}
        n_seen, n_steps, t0 = 0, 0, time.perf_counter()
        over = False
        for b in source.epoch(epoch):
            frac = (done + n_steps) / total
            if budget is not None:  # rank 0's clock decides, so every rank steps alike
                frac = max(frac, _broadcast((spent + time.perf_counter() - t0) / budget, device, world))
            if frac >= stop:
                over = True
                break
            crop = normalize(b["crop"].to(device))
            prims, kp = b["primitives"].to(device), b["keypoints"].to(device)
            forced = tc.teacher_forcing > 0 and bool(torch.rand((), generator=tf_rng) < tc.teacher_forcing)
            out = net(crop, prims if forced else None)
            l_rec, rec_axes = L.reconstruction_loss(out["primitives"], prims, kind=tc.rec_loss,
                                                   fg_weight=tc.rec_fg_weight)
            # forced batches teach the keypoints only: sigma learns the error of the keypoints
            # read from predicted primitives, the input it has at test time
            log_sigma = out["log_sigma"].detach() if forced and not tc.sigma_on_forced else out["log_sigma"]
            l_kp, _ = L.keypoint_nll(out["keypoints"], log_sigma, kp, scale=tc.kp_scale, beta=tc.kp_beta)
            loss = tc.lambda_rec * l_rec + tc.lambda_kp * l_kp
            l_g = l_d = torch.zeros((), device=device)
            if disc is not None:
                for p in disc.parameters():
                    p.requires_grad_(False)
                l_g = L.generator_loss(disc(out["primitives"].flatten(0, 1)))
                loss = loss + tc.lambda_adv * l_g
            if tc.lr_schedule == "cosine":  # per step, from lr to 0 over the whole run
                for g in opt_g.param_groups:
                    g["lr"] = 0.5 * tc.lr * (1 + math.cos(math.pi * frac))
            opt_g.zero_grad(set_to_none=True)
            loss.backward()
            opt_g.step()
            if disc is not None:
                for p in disc.parameters():
                    p.requires_grad_(True)
                l_d = L.discriminator_loss(disc(prims.flatten(0, 1)), disc(out["primitives"].detach().flatten(0, 1)))
                opt_d.zero_grad(set_to_none=True)
                l_d.backward()
                opt_d.step()
            with torch.no_grad():
                err = L.keypoint_error_px(out["keypoints"], kp).mean(0)
                sig = out["log_sigma"].exp().mean(0)
            n = len(crop)
            metrics = {"loss": loss.item(), "rec": l_rec.item(), "kp_nll": l_kp.item(), "adv_g": l_g.item(),
                       "adv_d": l_d.item(), **{f"kp_err_{a}": err[i].item() for i, a in enumerate("xyz")},
                       **{f"sigma_{a}": sig[i].item() for i, a in enumerate("xyz")},
                       **{f"rec_{a}": rec_axes[i].item() for i, a in enumerate("xyz")}}
            for k, v in metrics.items():
                sums[k] = sums.get(k, 0.0) + v * n
            n_seen += n
            n_steps += 1
            if progress and rank == 0:  # with a budget, total = the steps it allows at this pace
                est = total if budget is None else min(total, max(done + n_steps, round((done + n_steps) / frac)))
                progress(task, done + n_steps, max(done + n_steps, round(est * stop)), metrics)
        seconds = time.perf_counter() - t0
        spent, done = spent + seconds, done + n_steps
        if over and n_steps == 0:
            break
        row = {"epoch": float(epoch), **{k: v / max(1, n_seen) for k, v in sums.items()},
               "seconds": seconds, "steps": float(n_steps)}
        log.append(row)
        if rank == 0:
            ck = {"epoch": epoch, "model": _unwrap(net).state_dict(), "opt_g": opt_g.state_dict()}
            if disc is not None:
                ck |= {"disc": _unwrap(disc).state_dict(), "opt_d": opt_d.state_dict()}
            folder.mkdir(parents=True, exist_ok=True)
            _save(ck, folder / "last.pt")
            _write_log(folder / "log.csv", log)
        _barrier()
        if over:
            break
    return _unwrap(net), log, done


def _start_score(log: list[dict[str, float]], epochs: int = 3) -> float:
    """A start's score: the mean keypoint error (crop px, over the 3 axes) of its last
    ``epochs`` logged epochs, weighted by their steps; inf for an empty log."""
    rows = log[-epochs:]
    w = np.array([r.get("steps", 1.0) for r in rows], dtype=float)
    if not rows or w.sum() <= 0:
        return math.inf
    err = np.array([np.mean([r[f"kp_err_{a}"] for a in "xyz"]) for r in rows])
    return float((w * err).sum() / w.sum())


def _choose_start(dataset: Path, split: str, obj_id: int, cfg: ModelConfig, odir: Path, device: torch.device,
                  progress: Progress | None) -> int:
    """Run the ``train.starts`` short starts (``odir/start_SEED``), write ``odir/starts.json``
    and move the chosen one's checkpoint and log into ``odir``; returns its seed."""
    rank, world, _ = _dist()
    tc = cfg.train
    seeds = [tc.seed + k for k in range(tc.starts)]
    path = odir / "starts.json"
    if path.is_file():
        chosen = int(json.loads(path.read_text())["chosen"])
    else:
        rows = []
        for k, s in enumerate(seeds):
            _, log, steps = _fit(dataset, split, obj_id, cfg, odir / f"start_{s}", device, s, tc.start_fraction,
                                 f"obj {obj_id} start {k + 1}/{len(seeds)}", progress)
            rows.append({"seed": s, "kp_err_px": _start_score(log), "steps": steps,
                         "minutes": sum(r["seconds"] for r in log) / 60.0})
        chosen = min(rows, key=lambda r: r["kp_err_px"])["seed"]
        if rank == 0:
            write_json(path, {"fraction": tc.start_fraction, "score": "mean kp error (px) of the last 3 epochs",
                              "starts": _finite(rows), "chosen": chosen})
    chosen = int(_broadcast(float(chosen), device, world))
    if rank == 0 and (odir / f"start_{chosen}").is_dir():  # moved last, so a killed move resumes
        for name in ("log.csv", "last.pt"):
            if (odir / f"start_{chosen}" / name).is_file():
                os.replace(odir / f"start_{chosen}" / name, odir / name)
        for s in seeds:
            shutil.rmtree(odir / f"start_{s}", ignore_errors=True)
    _barrier()
    return chosen


def train_object(dataset: Path, split: str, obj_id: int, cfg: ModelConfig, run: Path, device: torch.device,
                 progress: Progress | None = None) -> Path:
    """Train (or resume) the pose network of one object.

    With ``train.starts`` > 1 the seed is chosen first (``_choose_start``) and its short
    start continued; otherwise ``train.seed`` trains from scratch.

    Args:
        dataset: dataset folder.
        split: the training split.
        obj_id: the object.
        cfg: the model configuration.
        run: the run folder.
        device: torch device.
        progress: progress reporter, or None.

    Returns:
        The path of its ``model.pt``.
    """
    rank = _dist()[0]
    odir = object_dir(run, obj_id)
    final = odir / "model.pt"
    if final.is_file():
        return final
    tc, dc, nc = cfg.train, cfg.data, cfg.net
    diameter = object_diameters(dataset)[obj_id]
    seed = tc.seed
    if tc.starts > 1:
        seed = _choose_start(dataset, split, obj_id, cfg, odir, device, progress)
    net, log, done = _fit(dataset, split, obj_id, cfg, odir, device, seed, 1.0, f"obj {obj_id}", progress)
    if rank == 0:
        if tc.sigma_fit.crops > 0:
            from .sigma_fit import fit_sigma

            fit = fit_sigma(net, dataset, split, obj_id, dc, tc.sigma_fit, tc.kp_scale, tc.kp_beta, tc.seed,
                            device, progress)
            write_json(odir / "sigma_fit.json", fit)
        sigma_o = None
        if tc.calibrate > 0:
            from .calibrate import calibrate

            cal = calibrate(net, dataset, calibration_split(cfg, split), obj_id, dc, tc.calibrate, tc.seed,
                            device, progress, source=tc.calibrate_on)
            sigma_o = cal["sigma_o"]
            write_json(odir / "calibration.json", _finite(cal))
        _save({"model": net.state_dict(), "net": json.loads(nc.model_dump_json()), "obj_id": obj_id,
               "diameter": diameter, "epochs": len(log), "steps": done, "seed": seed, "crop_size": dc.crop_size,
               "box_scale": dc.box_scale, "kp_scale": tc.kp_scale, "sigma_o": sigma_o}, final)
    _barrier()
    return final


# --------------------------------------------------------------------------- segmentation

def train_segnet(dataset: Path, split: str, obj_ids: list[int], cfg: ModelConfig, run: Path, device: torch.device,
                 progress: Progress | None = None) -> Path:
    """Train (or resume) the segmentation network over ``obj_ids``.

    Args:
        dataset: dataset folder.
        split: the training split.
        obj_ids: its classes' objects.
        cfg: the model configuration.
        run: the run folder.
        device: torch device.
        progress: progress reporter, or None.

    Returns:
        The path of its ``model.pt``.
    """
    rank, world, _ = _dist()
    sdir = Path(run) / "segnet"
    final = sdir / "model.pt"
    if final.is_file():
        return final
    sc = cfg.seg
    torch.manual_seed(sc.seed)
    ds = SegDataset(dataset, split, obj_ids, sc.width, sc.height, load_augmenter(cfg.data.augment), sc.seed)
    net = SegNet(n_classes=len(obj_ids) + 1, width=sc.net_width).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=sc.lr, betas=cfg.train.betas)
    last = sdir / "last.pt"
    start, log = _restore(sdir, {"model": net, "opt": opt})
    net = _ddp(net, device, world)
    steps_per_epoch = len(_loader(ds, sc.batch_size, 0, sc.seed, 0, world, rank))
    total = sc.epochs * steps_per_epoch
    for epoch in range(start, sc.epochs):
        ds.set_epoch(epoch)
        net.train()
        tot, inter, union, n_seen, t0 = 0.0, 0.0, 0.0, 0, time.perf_counter()
        for step, b in enumerate(_loader(ds, sc.batch_size, cfg.data.workers, sc.seed, epoch, world, rank)):
            x, y = normalize(b["image"].to(device)), b["labels"].to(device)
            logits = net(x)
            loss = torch.nn.functional.cross_entropy(logits, y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            with torch.no_grad():
                pred = logits.argmax(1)
                inter += ((pred == y) & (y > 0)).sum().item()
                union += ((pred > 0) | (y > 0)).sum().item()
            tot += loss.item() * len(x)
            n_seen += len(x)
            if progress and rank == 0:
                progress("segnet", epoch * steps_per_epoch + step + 1, total, {"loss": loss.item()})
        log.append({"epoch": float(epoch), "loss": tot / max(1, n_seen), "fg_iou": inter / max(1.0, union),
                    "seconds": time.perf_counter() - t0})
        if rank == 0:
            sdir.mkdir(parents=True, exist_ok=True)
            _save({"epoch": epoch, "model": _unwrap(net).state_dict(), "opt": opt.state_dict()}, last)
            _write_log(sdir / "log.csv", log)
        _barrier()
    if rank == 0:
        _save({"model": _unwrap(net).state_dict(), "obj_ids": list(obj_ids), "net_width": sc.net_width,
               "width": sc.width, "height": sc.height, "min_area": sc.min_area}, final)
    _barrier()
    return final


def train(dataset: str | Path, split: str, obj_ids: list[int], cfg: ModelConfig, run: str | Path,
          resume: bool = False, device: str = "auto", segnet: bool | None = None,
          progress: Progress | None = None) -> dict:
    """Train every object's pose network, then the segmentation network.

    Args:
        dataset: dataset folder.
        split: the training split.
        obj_ids: the objects.
        cfg: the model configuration.
        run: the run folder.
        resume: continue the run in ``run`` (it must describe the same training).
        device: torch device, or ``auto``.
        segnet: train the segmentation network; None for ``cfg.seg.enabled``.
        progress: progress reporter, or None.

    Returns:
        The run's metadata (``run.json``).

    Raises:
        RunMismatchError: ``resume`` on a run made for another dataset or object set.
    """
    dataset, run = Path(dataset), Path(run)
    rank, _, local = _dist()
    if rank == 0:
        clean_stale(run, recursive=True)  # temporaries of a killed earlier run
    dev = resolve_device(device, local)
    tc = cfg.train
    _diameters(dataset, obj_ids)  # an unknown object id fails first, by its name
    if tc.calibrate > 0:  # a bad calibration split fails before training, not after it
        from evaluation.bop import split_dir

        cal_split = calibration_split(cfg, split)
        split_dir(dataset, cal_split)
        if tc.calibrate_on == "dataset":
            from .calibrate import calibration_instances

            for o in obj_ids:
                calibration_instances(dataset, cal_split, o, cfg.data)
    if cfg.data.source != "dataset" or tc.sigma_fit.crops > 0 or (tc.calibrate > 0 and tc.calibrate_on == "online"):
        # the online renders' bad background source fails before run.json exists
        from .online import background_files
        background_files(cfg.data.online.backgrounds, dataset, split)
    meta = init_run(run, dataset, split, obj_ids, cfg, resume) if rank == 0 else None
    _barrier()
    for o in obj_ids:
        train_object(dataset, split, o, cfg, run, dev, progress)
    if cfg.seg.enabled if segnet is None else segnet:
        train_segnet(dataset, split, obj_ids, cfg, run, dev, progress)
    return meta or json.loads((run / "run.json").read_text())
