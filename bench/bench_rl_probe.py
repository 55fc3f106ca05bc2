"""Probe of TD3's networks during training: do the actor and critic still tell states apart?

Trains one method (default ``vanilla``) on braking as ``cogreward bench-rl`` builds it, with a
preset of ``rl_demo.presets`` changed by ``--td3 key=value`` and ``--route-length``, and every
``--every`` steps prints, for 400 observations of the replay buffer grouped by their TTC
(< 1.5 s, 1.5-4 s, >= 4 s):

- the standard deviation over states of the actor's and critics' features (mean over features):
  near zero means the network gives every state the same features;
- the critic's ``Q1(s, a)`` at ``a = -1, -0.5, 0, 0.5, 1`` (mean per group) and how many states
  prefer each action;
- the action head's input to its tanh, ``u`` (10th, 50th, 90th percentile): ``|u|`` above ~4
  is a saturated tanh whose gradient has vanished;
- the TTC head's mean prediction per group (s);

and the evaluation's collision rate on ``--eval-episodes`` episodes (seeds 10000 + i).

Usage::

    OMP_NUM_THREADS=1 python bench/bench_rl_probe.py --preset laptop --steps 3000 \\
        [--td3 pre_tanh_weight=0 learning_rate=1e-3] [--route-length 120]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

GROUPS = (("TTC < 1.5 s", 0.0, 1.5), ("1.5-4 s", 1.5, 4.0), ("TTC >= 4 s", 4.0, np.inf))
ACTIONS = np.linspace(-1.0, 1.0, 5)


def probe(model, n: int = 400, seed: int = 0) -> list[str]:
    """Lines describing the networks on ``n`` observations of the replay buffer."""
    import torch

    buffer = model.replay_buffer
    size = buffer.buffer_size if buffer.full else buffer.pos
    rows = np.random.default_rng(seed).choice(size, min(n, size), replace=False)
    obs = torch.as_tensor(buffer.observations[rows, 0]).float() / 255.0
    ttc = buffer.ttc[rows, 0]  # the TTC of the next observation: close enough to group by
    lines = []
    with torch.no_grad():
        actor_f = model.actor.extract_features(obs, model.actor.features_extractor)
        critic_f = model.critic.extract_features(obs, model.critic.features_extractor)
        u = model.actor.mu[:-1](actor_f).squeeze(-1).numpy()
        q = np.stack([model.critic.q1_forward(obs, torch.full((len(rows), 1), float(a)))
                      .squeeze(-1).numpy() for a in ACTIONS], axis=1)  # fmt: skip
        ttc_pred = model.actor.predict_ttc(obs).numpy() if model.has_ttc_head else None
    lines.append(f"features' std over states: actor {actor_f.std(0).mean():.2g}, critic "
                 f"{critic_f.std(0).mean():.2g}")  # fmt: skip
    for name, lo, hi in GROUPS:
        m = (ttc >= lo) & (ttc < hi)
        if not m.any():
            continue
        best = np.bincount(q[m].argmax(1), minlength=len(ACTIONS))
        u_pct = np.round(np.percentile(u[m], [10, 50, 90]), 2)
        line = (f"{name:11s} n={int(m.sum()):3d}  Q(a=-1..1) {np.round(q[m].mean(0), 2)}  "
                f"argmax counts {best}  u p10/50/90 {u_pct}")  # fmt: skip
        if ttc_pred is not None:
            line += f"  TTC head {ttc_pred[m].mean():.2f} s (true {ttc[m].mean():.2f})"
        lines.append(line)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="laptop")
    parser.add_argument("--method", default="vanilla")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--route-length", type=float, default=None)
    parser.add_argument(
        "--td3",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="TD3 settings over the preset's (SB3 names, CogTD3's options)",
    )
    parser.add_argument("--reward-model", default=None, help="for method 'ours'")
    parser.add_argument("--dataset", default=None, help="for methods 'bc', 'phil'")
    args = parser.parse_args()

    import torch

    # the same KEY=VALUE reading as the learning pilot (this script's folder is on sys.path)
    from bench_rl_learning import parse_value
    from stable_baselines3.common.logger import Logger

    from rl_demo.bench import SCENARIOS, RunSpec, build_run, evaluate
    from rl_demo.metrics import summarize
    from rl_demo.presets import PRESETS

    torch.set_num_threads(1)
    preset = PRESETS[args.preset]
    td3 = {**preset.td3, **{k: parse_value(v) for k, v in (kv.split("=", 1) for kv in args.td3)}}
    changes = {"td3": td3, "total_timesteps": args.steps}
    if args.route_length is not None:
        changes["route_length_m"] = args.route_length
    preset = preset.replace(**changes)
    print(f"{args.method} on braking, seed {args.seed}, route {preset.route_length_m}, td3 {td3}")
    model, _ = build_run(RunSpec("braking", args.method, args.seed, preset,
                                 reward_model=args.reward_model, dataset=args.dataset))  # fmt: skip
    model.set_logger(Logger(folder=None, output_formats=[]))
    done = 0
    while done < args.steps:
        chunk = min(args.every, args.steps - done)
        model.learn(chunk, reset_num_timesteps=False)
        done += chunk
        episodes, _, _ = evaluate(model, SCENARIOS["braking"], args.eval_episodes)
        print(f"-- step {done}: evaluation collision rate "
              f"{summarize(episodes)['collision_rate']:.2f}", flush=True)  # fmt: skip
        for line in probe(model):
            print("   " + line, flush=True)


if __name__ == "__main__":
    main()
