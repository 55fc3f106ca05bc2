"""Benchmark the reward models' inference speed: frames per second at batch 1 and 64.

Measures, in one run, on this CPU with one torch thread, every model of the registry (light
CNN, ResNet-18, Swin-T, ConvNeXt-T; random initialisation: speed does not depend on the
weights) from uint8 stacks to probabilities (normalisation + forward + sigmoid, as the reward
does), and prints:

* stacks per second for each model at batch 1 and batch 64, and parameters;
* the ratio light / ResNet-18 at each batch size;
* the time the light model saves over ResNet-18 for 1M RL steps (one reward call of batch 1
  per step): ``1e6 / fps_resnet18 - 1e6 / fps_light``;
* with ``--model-dir``, the same for a trained checkpoint through ``CognitiveReward`` (input
  checks included) and its ONNX export.

Usage: ``python bench/bench_reward_speed.py [--models light,resnet18,swin_t,convnext_t]
[--seconds 2] [--height 45 --width 80] [--model-dir DIR]``.

The CV accuracy of light vs ResNet-18 on the same folds comes from the command line itself:
``cogreward train-reward EXPORT --out DIR --models light,resnet18 --shuffled-control``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default="light,resnet18,swin_t,convnext_t")
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--height", type=int, default=45)
    parser.add_argument("--width", type=int, default=80)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=float, default=1e6, help="RL steps for the saving")
    parser.add_argument("--model-dir", type=Path, default=None, help="a trained model folder")
    args = parser.parse_args()

    import torch

    from rewardmodel.models import build_model, count_parameters, parse_models
    from rewardmodel.speed import frames_per_second, random_stacks

    torch.set_num_threads(args.threads)
    shape = (args.height, args.width)
    names = parse_models(args.models)
    print(f"torch {torch.__version__}, {platform.processor() or platform.machine()}, "
          f"{torch.get_num_threads()} thread(s), input uint8 [B, {args.frames}, {shape[0]}, "
          f"{shape[1]}]")  # fmt: skip
    fps: dict[str, dict[int, float]] = {}
    print(f"{'model':<12}{'params':>12}{'fps b=1':>12}{'fps b=64':>12}")
    for name in names:
        torch.manual_seed(0)
        model = build_model(name, args.frames).eval()
        fps[name] = {
            b: frames_per_second(
                model,
                batch_size=b,
                n_frames=args.frames,
                frame_shape=shape,
                min_time_s=args.seconds,
            )  # fmt: skip
            for b in (1, 64)
        }
        print(f"{name:<12}{count_parameters(model):>12,}{fps[name][1]:>12.1f}"
              f"{fps[name][64]:>12.1f}")  # fmt: skip
    if "light" in fps and "resnet18" in fps:
        light, resnet = fps["light"], fps["resnet18"]
        for b in (1, 64):
            print(f"ratio light / resnet18 at batch {b}: {light[b] / resnet[b]:.1f}x")
        saved_s = args.steps / resnet[1] - args.steps / light[1]
        print(f"time saved by light over resnet18 for {args.steps:.0e} RL steps (batch 1): "
              f"{saved_s / 3600:.2f} h ({args.steps / resnet[1] / 3600:.2f} h vs "
              f"{args.steps / light[1] / 3600:.3f} h)")  # fmt: skip
    if args.model_dir is not None:
        from rewardmodel import CognitiveReward

        batch64 = random_stacks(64, args.frames, shape).numpy()
        for backend in ("torch", "onnx"):
            reward = CognitiveReward.load(args.model_dir, backend=backend)
            for b, batch in ((1, batch64[:1]), (64, batch64)):
                n, start = 0, time.perf_counter()
                while time.perf_counter() - start < args.seconds:
                    reward(batch)
                    n += 1
                rate = n * b / (time.perf_counter() - start)
                print(f"CognitiveReward ({backend}, checks on) batch {b}: {rate:.1f} fps")


if __name__ == "__main__":
    main()
