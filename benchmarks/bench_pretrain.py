"""Pre-training step time and peak memory: SPA and MAE at the ``tiny`` and ``vit-b`` presets.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_pretrain.py            # all cases
    .venv/bin/python benchmarks/bench_pretrain.py --cases tiny:spa:2:4:6 vit-b:mae:1:2:2

A case is ``preset:method:batch:views:steps[:key=value,key=value]`` (optional config overrides,
e.g. ``vit-b:spa:1:2:2:grid_x=64,grid_y=64,grid_z=16,semantic_dim=64`` for the ViT-B encoder
with a smaller volume than the paper's 128×128×32 × 1280-channel semantics). Each case runs in its own process (so its
peak RSS is its own) through the real loop (:func:`spa_lite.pretrain.run`: augmentation,
forward, backward, clipping, AdamW, OneCycle, EMA, checkpoint at the end) on in-memory
synthetic rooms at the preset's image size (64 px tiny, 224 px vit-b). The step time is
the median of the logged ``time_s`` without the first (warm-up) step; ``cpu_s`` (process
CPU time, all threads) is reported beside it because it hardly depends on the machine's load. On a GPU the CUDA
peak allocation is reported too. Writes ``results/bench/pretrain.json`` with the
environment. On a shared machine the numbers are an upper bound: say how loaded it was.

Phase table (``--phases``): one tiny SPA step split into encoder, upsampler, volume (bounds,
deformable attention, LayerNorm, refine conv), heads, render (rays, NeuS sampling, shading) and
losses (+ metrics and diagnostics), forward and backward, then gradient clipping and AdamW — CPU
milliseconds (``time.process_time``), median over steps after a warm-up, with the load average::

    .venv/bin/python benchmarks/bench_pretrain.py --phases --threads 1 --rounds 2 \
        --variant kernels-off:SPA_LITE_KERNELS=off --baseline-rev d1f568d~1

Backward phases are cut where the gradient reaches each part's output (tensor hooks: autograd runs
the later parts' nodes first). ``--variant NAME:ENV=VAL[,ENV=VAL]`` adds a run with environment
changes; ``--baseline-rev REV`` adds the tree at REV (``--baseline-paths``: only those files from
REV, the rest from the working tree, e.g. the speed-owned files); variants run interleaved
(A/B/A/B, ``--rounds``) so the machine's load falls on all alike. Writes
``results/bench/pretrain_phases.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CASES = ["tiny:spa:2:4:8", "tiny:mae:2:4:8", "vit-b:mae:1:2:3",
                 "vit-b:spa:1:2:2:grid_x=64,grid_y=64,grid_z=16,semantic_dim=64", "vit-b:spa:1:2:2"]


def run_case(spec: str, device: str) -> dict:
    import torch
    from torch.utils.data import Dataset

    from spa_lite.model.encoder import ENCODER_PRESETS
    from spa_lite.pretrain import run
    from spa_lite.train.synthetic import SyntheticRooms
    import pandas as pd

    preset, method, batch, views, steps, *rest = spec.split(":")
    batch, views, steps = int(batch), int(views), int(steps)
    overrides = {}
    for kv in (rest[0].split(",") if rest and rest[0] else []):
        k, _, v = kv.partition("=")
        overrides[k] = json.loads(v)
    size = ENCODER_PRESETS[preset]["img_size"]
    rooms = SyntheticRooms(scenes=max(2, batch), views=views, size=size, seed=0)

    class InMemory(Dataset):
        def __init__(self, items):
            self.items = items

        def __len__(self):
            return len(self.items)

        def __getitem__(self, i):
            return self.items[i]

    data = InMemory([rooms[i] for i in range(len(rooms))])
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="spa_bench_") as tmp:
        out = run(method=method, preset=preset, data=data, out=Path(tmp) / "run", steps=steps, batch_size=batch,
                  grad_accum=1, ckpt_every=steps, device=device, progress=False, **overrides)
        df = pd.read_csv(out / "metrics.csv")
    times = df["time_s"].tolist()[1:] or df["time_s"].tolist()
    cpu = df["cpu_s"].tolist()[1:] or df["cpu_s"].tolist()
    res = {"case": spec, "overrides": overrides, "preset": preset, "method": method, "batch": batch, "views": views, "size": size,
           "steps": steps, "step_s_median": statistics.median(times), "step_s_min": min(times),
           "cpu_s_per_step_median": statistics.median(cpu),
           "images_per_s": batch * views / statistics.median(times),
           "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
           "wall_s": time.perf_counter() - t0, "torch_threads": torch.get_num_threads(),
           "final_loss": float(df["loss"].iloc[-1]), "loadavg": os.getloadavg()}
    if torch.cuda.is_available() and device != "cpu":
        res["cuda_max_memory_gb"] = torch.cuda.max_memory_allocated() / 2**30
    return res


PHASES = ("encoder", "upsampler", "volume", "heads", "render", "losses")


def phase_step(model, batch, optimizer, gen, clip: float = 1.0) -> dict:
    """One optimizer step of an SPAModel with per-phase CPU seconds (forward, backward, clip, AdamW)."""
    import torch
    import spa_lite.model.spa as spa

    now = time.process_time
    t: dict[str, float] = {}

    def mark(k, first=False):
        v = now()
        t[k] = min(t.get(k, v), v) if first else max(t.get(k, v), v)

    def on_grad(k):
        return lambda g: mark(k)

    def watch(x, k):
        if torch.is_tensor(x) and x.requires_grad:
            x.register_hook(on_grad(k))

    def watch_all(out, k):
        for o in (out.values() if isinstance(out, dict) else out if isinstance(out, tuple) else (out,)):
            watch(o, k)

    def pre(name, grad_key=None):
        def hook(module, args):  # returns None: the arguments stay as they are
            mark(f"{name}:in", True)
            if grad_key:
                watch(args[0], grad_key)
        return hook

    def post(name):
        def hook(module, args, out):
            mark(f"{name}:out")
            watch_all(out, f"g:{name}")
        return hook

    # SPAModel calls the upsampler's forward_split (the [CLS]-constant half once per image), which
    # module hooks do not see: time it through a wrapper on the instance
    split = model.upsampler.forward_split

    def timed_split(x, cls):
        pre("upsampler", "g:encoder")(None, (x,))
        out = split(x, cls)
        post("upsampler")(None, (x,), out)
        return out

    model.upsampler.forward_split = timed_split
    hooks = [model.volume.register_forward_hook(post("volume")),
             model.heads.register_forward_pre_hook(pre("heads")),
             model.heads.register_forward_hook(post("heads"))]
    render = spa.render_rays

    def timed_render(*a, **k):
        out = render(*a, **k)
        # identity views: their gradients arrive when the loss phase is done with them
        out = {n: v.view_as(v) if torch.is_tensor(v) and v.requires_grad else v for n, v in out.items()}
        mark("render:out")
        watch_all(out, "g:render")
        return out

    spa.render_rays = timed_render
    try:
        optimizer.zero_grad(set_to_none=True)
        t0 = now()
        out = model(batch, generator=gen)
        t1 = now()
        out["loss"].backward()
        t2 = now()
        torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], clip)
        t3 = now()
        optimizer.step()
        t4 = now()
    finally:
        spa.render_rays = render
        del model.upsampler.forward_split
        for h in hooks:
            h.remove()
    fwd = {"encoder": t["upsampler:in"] - t0, "upsampler": t["upsampler:out"] - t["upsampler:in"],
           "volume": t["volume:out"] - t["upsampler:out"], "heads": t["heads:out"] - t["heads:in"],
           "render": t["render:out"] - t["heads:out"], "losses": t1 - t["render:out"]}
    fwd["volume"] += t["heads:in"] - t["volume:out"]  # nothing runs between volume and heads
    bwd = {"losses": t["g:render"] - t1, "render": t["g:heads"] - t["g:render"], "heads": t["g:volume"] - t["g:heads"],
           "volume": t["g:upsampler"] - t["g:volume"], "upsampler": t["g:encoder"] - t["g:upsampler"],
           "encoder": t2 - t["g:encoder"]}
    return {"fwd": fwd, "bwd": bwd, "clip": t3 - t2, "optimizer": t4 - t3, "step": t4 - t0,
            "loss": float(out["loss"].detach())}


def run_phases(spec: str, steps: int) -> dict:
    import torch
    from torch.utils.data import default_collate

    from spa_lite.model.encoder import ENCODER_PRESETS
    from spa_lite.configs import make_config
    from spa_lite.pretrain import build_model
    from spa_lite.train.optim import build_optimizer
    from spa_lite.train.synthetic import SyntheticRooms

    preset, method, batch, views, _, *rest = spec.split(":")
    overrides = {k: json.loads(v) for k, _, v in (kv.partition("=") for kv in (rest[0].split(",") if rest and rest[0] else []))}
    cfg = make_config(method, preset, {"steps": 1000, **overrides})
    torch.set_flush_denormal(True)  # as the training loop does on CPU (utils.device.flush_denormals)
    model = build_model(cfg)
    size = ENCODER_PRESETS[preset]["img_size"]
    rooms = SyntheticRooms(scenes=int(batch), views=int(views), size=size, seed=0)
    data = default_collate([rooms[i] for i in range(int(batch))])
    optimizer, _ = build_optimizer(model, cfg.train)
    model.train()
    gen = torch.Generator().manual_seed(0)
    rows = [phase_step(model, data, optimizer, gen) for _ in range(steps + 1)][1:]  # first = warm-up
    med = lambda xs: 1000 * statistics.median(xs)  # noqa: E731
    res = {"fwd": {p: med([r["fwd"][p] for r in rows]) for p in PHASES},
           "bwd": {p: med([r["bwd"][p] for r in rows]) for p in PHASES},
           "clip": med([r["clip"] for r in rows]), "optimizer": med([r["optimizer"] for r in rows]),
           "step": med([r["step"] for r in rows]), "losses": [r["loss"] for r in rows],
           "torch_threads": torch.get_num_threads(), "loadavg": os.getloadavg()}
    import spa_lite.model.deform_attn as attn_module

    kernels = getattr(attn_module, "kernels", None)  # None: a tree from before the fused kernels
    res["kernels"] = None if kernels is None else kernels.use_kernels(torch.zeros(1))
    return res


def _baseline_tree(rev: str, paths: list[str]) -> str:
    """A temporary copy of the working tree's ``spa_lite`` with ``paths`` (default: all) taken from ``rev``."""
    import shutil

    tmp = Path(tempfile.mkdtemp(prefix="spa_bench_base_"))
    shutil.copytree(ROOT / "spa_lite", tmp / "spa_lite", ignore=shutil.ignore_patterns("__pycache__"))
    if not paths:
        shutil.rmtree(tmp / "spa_lite")
        archive = subprocess.run(["git", "archive", rev, "spa_lite"], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        return str(tmp)
    for p in paths:
        dst = tmp / p
        shown = subprocess.run(["git", "show", f"{rev}:{p}"], cwd=ROOT, capture_output=True)
        if shown.returncode:  # not in rev: the file did not exist then
            if dst.is_dir():
                shutil.rmtree(dst)
            elif dst.exists():
                dst.unlink()
        else:
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_bytes(shown.stdout)
    return str(tmp)


def phases_main(args) -> None:
    variants: list[tuple[str, dict]] = [("current", {})]
    for v in args.variant:
        name, _, spec = v.partition(":")
        variants.append((name, dict(kv.split("=", 1) for kv in spec.split(",") if kv)))
    if args.baseline_rev:
        variants.insert(0, (f"baseline {args.baseline_rev}",
                            {"PYTHONPATH": _baseline_tree(args.baseline_rev, args.baseline_paths)}))
    results: dict[str, list[dict]] = {n: [] for n, _ in variants}
    try:
        _run_variants(args, variants, results)
    finally:
        if args.baseline_rev:
            import shutil

            shutil.rmtree(variants[0][1]["PYTHONPATH"], ignore_errors=True)
    _print_phases(args, variants, results)


def _run_variants(args, variants, results) -> None:
    for _ in range(args.rounds):
        for name, env in variants:
            e = {**os.environ, **env}
            if args.threads:
                e["OMP_NUM_THREADS"] = str(args.threads)
            cmd = [sys.executable, str(Path(__file__).resolve()), "--_phases_child", args.case,
                   "--steps-per-case", str(args.steps_per_case)]
            p = subprocess.run(cmd, capture_output=True, text=True, env=e, cwd=ROOT)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            if not line:
                raise SystemExit(f"variant {name!r} failed:\n{p.stderr[-3000:]}")
            results[name].append(json.loads(line[-1][7:]))


def _print_phases(args, variants, results) -> None:
    from spa_lite.utils.env import environment_info
    from spa_lite.utils.io import atomic_write_json

    med = lambda xs: statistics.median(xs)  # noqa: E731
    table = {}
    for name, rs in results.items():
        table[name] = {"fwd": {p: med([r["fwd"][p] for r in rs]) for p in PHASES},
                       "bwd": {p: med([r["bwd"][p] for r in rs]) for p in PHASES},
                       **{k: med([r[k] for r in rs]) for k in ("clip", "optimizer", "step")},
                       "loadavg": [r["loadavg"] for r in rs], "kernels": rs[0]["kernels"],
                       "loss_first_steps": rs[0]["losses"][:3], "threads": rs[0]["torch_threads"]}
    names = list(table)
    print(f"case {args.case}, CPU ms per step (median of {args.steps_per_case} steps × {args.rounds} rounds), "
          f"threads {table[names[0]]['threads']}")
    print(f"{'phase':22s}" + "".join(f"{n[:20]:>22s}" for n in names))
    for p in PHASES:
        for part in ("fwd", "bwd"):
            print(f"{p + ' ' + part:22s}" + "".join(f"{table[n][part][p]:22.1f}" for n in names))
    for part in ("fwd", "bwd"):
        print(f"{'enc + upsampler ' + part:22s}" + "".join(
            f"{table[n][part]['encoder'] + table[n][part]['upsampler']:22.1f}" for n in names))
    for k in ("clip", "optimizer", "step"):
        print(f"{k:22s}" + "".join(f"{table[n][k]:22.1f}" for n in names))
    print(f"{'kernels used':22s}" + "".join(f"{str(table[n]['kernels']):>22s}" for n in names))
    print("load averages (1, 5, 15 min) per run: " + "; ".join(
        f"{n}: " + ", ".join("/".join(f"{x:.1f}" for x in la) for la in table[n]["loadavg"]) for n in names))
    print("first losses: " + "; ".join(f"{n}: {table[n]['loss_first_steps']}" for n in names))
    atomic_write_json(args.out_phases, {"case": args.case, "rounds": args.rounds, "steps": args.steps_per_case,
                                        "variants": {n: env for n, env in variants}, "table": table,
                                        "runs": results, "environment": environment_info()})
    print(f"wrote {args.out_phases}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=DEFAULT_CASES, help="preset:method:batch:views:steps")
    ap.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    ap.add_argument("--timeout", type=int, default=1800, help="seconds per case")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench" / "pretrain.json"))
    ap.add_argument("--threads", type=int, default=None, help="OMP_NUM_THREADS of every case's process")
    ap.add_argument("--phases", action="store_true", help="the per-phase table of one case (see the docstring)")
    ap.add_argument("--case", default="tiny:spa:2:4:8", help="--phases: the case (steps field ignored)")
    ap.add_argument("--steps-per-case", type=int, default=5, help="--phases: timed steps per run (after a warm-up)")
    ap.add_argument("--rounds", type=int, default=2, help="--phases: interleaved rounds over the variants")
    ap.add_argument("--variant", action="append", default=[], help="--phases: NAME:ENV=VAL[,ENV=VAL]")
    ap.add_argument("--baseline-rev", default=None, help="--phases: also run the tree at this git revision")
    ap.add_argument("--baseline-paths", nargs="*", default=[], help="--phases: only these files from the revision")
    ap.add_argument("--out-phases", default=str(ROOT / "results" / "bench" / "pretrain_phases.json"))
    ap.add_argument("--_child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--_phases_child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._phases_child:
        import torch

        torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", torch.get_num_threads())))
        print("RESULT " + json.dumps(run_phases(args._phases_child, args.steps_per_case)), flush=True)
        return
    if args._child:
        print("RESULT " + json.dumps(run_case(args._child, args.device)), flush=True)
        return
    if args.phases:
        phases_main(args)
        return
    from spa_lite.utils.env import environment_info
    from spa_lite.utils.io import atomic_write_json

    rows = []
    load = os.getloadavg()
    for spec in args.cases:
        cmd = [sys.executable, __file__, "--_child", spec, "--device", args.device]
        env = {**os.environ, **({"OMP_NUM_THREADS": str(args.threads)} if args.threads else {})}
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout, env=env)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            row = json.loads(line[-1][7:]) if line else {"case": spec, "error": p.stderr[-2000:]}
        except subprocess.TimeoutExpired:
            row = {"case": spec, "error": f"timeout after {args.timeout}s"}
        rows.append(row)
        if "error" in row:
            print(f"{spec:22s} ERROR {row['error'][-300:]}")
        else:
            extra = f"  cuda {row['cuda_max_memory_gb']:.2f} GB" if "cuda_max_memory_gb" in row else ""
            print(f"{spec:22s} {row['step_s_median']:8.3f} s/step (CPU {row['cpu_s_per_step_median']:.3f} s)  "
                  f"{row['images_per_s']:7.2f} img/s  "
                  f"peak RSS {row['peak_rss_gb']:.2f} GB{extra}", flush=True)
    atomic_write_json(args.out, {"cases": rows, "loadavg_before": load, "loadavg_after": os.getloadavg(),
                                 "environment": environment_info()})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
