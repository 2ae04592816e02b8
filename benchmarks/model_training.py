"""Time VAE (+ RBM) training: the paper's network against the project's default, side by side.

    python benchmarks/model_training.py --world bw-h --seed 0 [--threads 1] [--epochs-original 120] [--epochs-paper 120]

Configurations: the default; the prototype's fast 5x5 conv decoder; the original code's encoder with the
project's dense decoder (``VAEConfig.original``, lr 1e-3); the paper's network as written
(``VAEConfig.paper``: original encoder, mirrored conv decoder, lr 1e-4). ``--only`` picks some by
their number (0-3); fewer epochs than 120 measure the per-epoch cost, to extrapolate.

Prints wall and CPU seconds per configuration on the same collected data (default episodes).
On a shared machine wall time depends on the other processes; CPU time is the steadier number.
"""

from __future__ import annotations

import argparse
import time

import torch

from mtrlx.data.collect import CollectConfig, collect
from mtrlx.models.rbm import RBMConfig
from mtrlx.models.train import fit_rbm_to_dataset, start_window
from mtrlx.models.vae import VAEConfig, train_vae
from mtrlx.registry import get_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="bw-h")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=CollectConfig().episodes)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--epochs-original", type=int, default=120)
    ap.add_argument("--epochs-paper", type=int, default=120)
    ap.add_argument("--skip-original", action="store_true")
    ap.add_argument("--only", type=int, nargs="+", default=None, help="configuration numbers to run (0-3)")
    args = ap.parse_args()
    w = get_world(args.world)
    ds = collect(w, args.episodes, args.seed)
    configs = [("default", VAEConfig())]
    configs.append(("default, 5x5 conv decoder (prototype's fast)", VAEConfig(decoder="conv", enc_channels=(32, 64))))
    if not args.skip_original:
        configs.append(("original encoder + dense decoder, lr 1e-3",
                        VAEConfig.original(lr=1e-3, epochs=args.epochs_original)))
        configs.append(("paper (encoder + mirrored conv dec), lr 1e-4", VAEConfig.paper(epochs=args.epochs_paper)))
    if args.only is not None:
        configs = [c for i, c in enumerate(configs) if i in args.only]
    print(f"{w.name}: {len(ds)} samples, torch {torch.__version__}")
    print(f"{'config':45s} {'epochs':>6s} {'threads':>7s} {'wall s':>8s} {'cpu s':>8s} {'rbm s':>6s} {'loss':>9s}")
    for name, cfg in configs:
        for th in args.threads:
            t0, c0 = time.perf_counter(), time.process_time()
            vae, hist = train_vae(ds, cfg, args.seed, threads=th)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            _, rh = fit_rbm_to_dataset(vae, ds, RBMConfig(), args.seed, start=start_window(w))
            loss = hist["loss"][-1] if hist["loss"] else float("nan")
            print(f"{name:45s} {cfg.epochs:6d} {th:7d} {wall:8.1f} {cpu:8.1f} {rh['seconds']:6.1f} {loss:9.1f}", flush=True)


if __name__ == "__main__":
    main()
