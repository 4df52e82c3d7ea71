"""Shield your own policy, end to end, in one script.

1. make demonstrations (`safechem_core.demos.collect_episodes`, the task's scripted policy);
2. train a small torch policy on them: M MLPs (an ensemble) or one MLP with dropout (MC
   dropout, sampled K times);
3. wrap it as an `UncertaintyEstimator` (`safechem_core.policies`), calibrate thresholds on
   the variance of its successful episodes, build a `Shield`;
4. evaluate on unseen episodes with and without the shield and print the table.

    python examples/own-policy/own_policy.py                  # toy task, 5-member ensemble
    python examples/own-policy/own_policy.py --wrap sampled   # one stochastic policy, K = 8

`main()` returns the table's rows, so a test can run it on a tiny configuration.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

import safechem_core
from safechem_core.demos import collect_episodes
from safechem_core.layout import ACTION_DIM, CONTROL_DT_S, JOINT_POS, OBS_DIM
from safechem_core.policies import (
    PolicyEnsemble,
    PolicyEnsembleConfig,
    SampledPolicy,
    SampledPolicyConfig,
)

#: simulator -> (task, scripted demonstrator, backup controller)
SETUPS = {
    "toy": ("toy", "toy", "toy"),
    "mujoco": ("lift", "fsm-demo", "fsm"),
}


# ---------------------------------------------------------------------------------- the policy


def reference(obs: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """What the policy's output is relative to: the measured joints (gripper: absolute).

    Predicting ``target - joints`` rather than the absolute targets is what makes a small
    MLP track a demonstration (the same choice as the BC-RNN recipe's ``joint_delta``).
    """
    ref = obs[..., :ACTION_DIM] * 0.0
    ref[..., :7] = obs[..., JOINT_POS]
    return ref


class MlpPolicy(torch.nn.Module):
    """obs (B, 29) -> action (B, 8); inputs and outputs normalised with the demos' statistics.

    With ``dropout > 0`` and left in train mode it is a stochastic policy (MC dropout): each
    call draws new dropout masks from torch's generator, which `SampledPolicy` seeds per env
    (``sample_with="torch_rng"``).
    """

    def __init__(
        self, obs: np.ndarray, act: np.ndarray, bounds: np.ndarray, *, hidden: int, dropout: float
    ) -> None:
        super().__init__()
        as_t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        # the env's command range: the shield's envelope faults a learned command outside it
        self.register_buffer("low", as_t(bounds[0]))
        self.register_buffer("high", as_t(bounds[1]))
        self.register_buffer("obs_mean", as_t(obs.mean(0)))
        self.register_buffer("obs_std", as_t(np.maximum(obs.std(0), 1e-3)))  # constant inputs
        self.register_buffer("act_mean", as_t(act.mean(0)))
        self.register_buffer("act_std", as_t(np.maximum(act.std(0), 1e-3)))
        self.net = torch.nn.Sequential(
            torch.nn.Linear(OBS_DIM, hidden),
            torch.nn.ReLU(),
            torch.nn.Dropout(dropout),
            torch.nn.Linear(hidden, hidden),
            torch.nn.ReLU(),
            torch.nn.Dropout(dropout),
            torch.nn.Linear(hidden, ACTION_DIM),
        )

    def normalised(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net((obs - self.obs_mean) / self.obs_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        target = self.normalised(obs) * self.act_std + self.act_mean + reference(obs)
        return torch.clamp(target, self.low, self.high)


class CommandFilter(torch.nn.Module):
    """Keeps a policy's joint targets within the rates a real arm can follow (a recurrent wrapper).

    The shield's envelope treats a learned command that moves faster than the joint velocity
    limits, or accelerates harder than the acceleration bound, from the previous commands as a
    fault, and the raw output of a small MLP jitters by about that much. This wrapper bounds
    each step at 80 % of both. Its state (the last two commands) is adapter-held: the
    `policy(obs, state) -> (action, state)` shape with `initial_state(n)`, which
    `safechem_core.policies` keeps per member and per env and clears at each env's reset.
    """

    def __init__(self, policy: torch.nn.Module, vel_rad_s: np.ndarray, acc_rad_s2: float):
        super().__init__()
        self.policy = policy
        self.register_buffer("dv", torch.as_tensor(0.8 * vel_rad_s * CONTROL_DT_S).float())
        self.da = 0.8 * acc_rad_s2 * CONTROL_DT_S**2

    def initial_state(self, n: int) -> torch.Tensor:
        return torch.full((n, 2, 7), float("nan"))  # no command yet: nothing to bound against

    def forward(self, obs: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        act = self.policy(obs).clone()
        prev, prev2 = state[:, 0], state[:, 1]
        # velocity: within dv of the previous command; acceleration: within da of 2 prev - prev2
        q = torch.where(prev.isnan(), act[:, :7], prev)
        q_next = torch.minimum(torch.maximum(act[:, :7], q - self.dv), q + self.dv)
        centre = 2 * prev - prev2
        ok = ~centre.isnan()
        bounded = torch.minimum(torch.maximum(q_next, centre - self.da), centre + self.da)
        act[:, :7] = torch.where(ok, bounded, q_next)
        return act, torch.stack([act[:, :7], prev], dim=1)


def train(
    obs: np.ndarray,
    act: np.ndarray,
    bounds: np.ndarray,
    *,
    seed: int,
    dropout: float,
    epochs: int,
    hidden: int,
) -> MlpPolicy:
    """Behaviour cloning (MSE on the normalised actions) on a bootstrap resample."""
    torch.manual_seed(seed)
    rows = np.random.default_rng(seed).integers(0, len(obs), len(obs))  # bootstrap resample
    policy = MlpPolicy(obs, act, bounds, hidden=hidden, dropout=dropout)
    x = torch.as_tensor(obs[rows], dtype=torch.float32)
    y = (torch.as_tensor(act[rows], dtype=torch.float32) - policy.act_mean) / policy.act_std
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    batches = max(1, len(x) // 512)
    for _ in range(epochs):
        for idx in torch.randperm(len(x)).chunk(batches):
            loss = ((policy.normalised(x[idx]) - y[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return policy.eval()


# ---------------------------------------------------------------------------------- rollouts


@dataclass
class Episodes:
    """Per episode: success, violation, the backup took over, sigma2 of its learned steps."""

    success: np.ndarray
    violation: np.ndarray
    intervened: np.ndarray
    sigma2: list[np.ndarray]


def run_episodes(env: safechem_core.TaskEnv, shield: object, seeds: Sequence[int]) -> Episodes:
    """Run one episode per seed, `env.n_envs` at a time, each to its end."""
    n = env.n_envs
    success, violation, intervened, sigma2 = [], [], [], []
    for start in range(0, len(seeds), n):
        wave = np.array(
            list(seeds[start : start + n]) + [seeds[0]] * (n - len(seeds[start : start + n]))
        )
        obs, _ = env.reset(seed=wave)
        shield.reset(n_envs=n)
        alive = np.ones(n, dtype=bool)
        done = {"success": np.zeros(n, bool), "violation": np.zeros(n, bool)}
        switched = np.zeros(n, dtype=bool)
        trace: list[list[np.ndarray]] = [[] for _ in range(n)]
        while alive.any():
            action, info = shield.step(obs, env.task_state())
            for i in np.flatnonzero(alive & ~info.switched):
                trace[i].append(info.sigma2[i])
            switched |= info.switched & alive
            obs, _, term, trunc, step_info = env.step(action)
            done["success"] |= alive & step_info["success"]
            done["violation"] |= alive & step_info["safety_violation"]
            alive &= ~(term | trunc)
        k = min(n, len(seeds) - start)
        success += done["success"][:k].tolist()
        violation += done["violation"][:k].tolist()
        intervened += switched[:k].tolist()
        sigma2 += [np.array(t).reshape(-1, info.sigma2.shape[1]) for t in trace[:k]]
    return Episodes(np.array(success), np.array(violation), np.array(intervened), sigma2)


def replay_sigma2(estimator: object, obs: np.ndarray) -> np.ndarray:
    """`(T, 7)` the estimator's arm-joint variance along one recorded episode `(T, 29)`."""
    estimator.reset(n_envs=1)
    return np.stack([estimator.predict(o[None]).sigma2[0, :7] for o in obs])


# ---------------------------------------------------------------------------------- main


def smooth(sim: str, policy: torch.nn.Module) -> torch.nn.Module:
    """The FP3 simulators' policies go through `CommandFilter` (the toy robot needs none)."""
    if sim == "toy":
        return policy
    from safechem_core.robot import load_description
    from safechem_core.schemas import EnvelopeConfig

    env = EnvelopeConfig()  # the envelope's defaults: the bound the shield applies
    vel = np.asarray(load_description().joint_vel_limit, dtype=float)
    return CommandFilter(policy, vel, env.acceleration_limit_rad_s2 * env.acceleration_scale)


def build_estimator(
    args: argparse.Namespace, obs: np.ndarray, act: np.ndarray, bounds: np.ndarray
) -> object:
    """The trained policy as an `UncertaintyEstimator`: M members or one sampled K times."""
    fit = {"epochs": args.epochs, "hidden": args.hidden}
    if args.wrap == "ensemble":
        members = [
            smooth(args.sim, train(obs, act, bounds, seed=m, dropout=0.0, **fit))
            for m in range(args.members)
        ]
        return PolicyEnsemble(members, PolicyEnsembleConfig(n_members=args.members))
    policy = smooth(args.sim, train(obs, act, bounds, seed=0, dropout=args.dropout, **fit))
    policy.train()  # MC dropout: the dropout layers stay on when sampled
    cfg = SampledPolicyConfig(n_samples=args.samples, seed=args.seed, sample_with="torch_rng")
    return SampledPolicy(policy, cfg)


def main(argv: Sequence[str] | None = None) -> list[dict[str, float | str]]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sim", choices=sorted(SETUPS), default="toy")
    p.add_argument("--wrap", choices=["ensemble", "sampled"], default="ensemble")
    p.add_argument("--demos", type=int, default=40, help="demonstrations to train on")
    p.add_argument("--members", type=int, default=5, help="ensemble size M")
    p.add_argument("--samples", type=int, default=8, help="samples per step K (--wrap sampled)")
    p.add_argument("--dropout", type=float, default=0.02, help="MC dropout rate (--wrap sampled)")
    p.add_argument("--epochs", type=int, default=150)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--calibration", type=int, default=40, help="episodes to calibrate on")
    p.add_argument("--episodes", type=int, default=100, help="episodes to evaluate")
    p.add_argument("--n-envs", type=int, default=20)
    p.add_argument("--quantile", type=float, default=0.99)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    task, demonstrator, backup_name = SETUPS[args.sim]

    n_held = max(2, args.demos // 5)
    demos, _ = collect_episodes(
        args.sim, task, args.demos + n_held, seed=args.seed, policy=demonstrator
    )
    demos, held_out = demos[: args.demos], demos[args.demos :]
    obs = np.concatenate([d.obs for d in demos])
    act = np.concatenate([d.actions for d in demos]) - reference(obs)
    env = safechem_core.make_env(args.sim, task, n_envs=args.n_envs)
    estimator = build_estimator(args, obs, act, np.stack([env.action_low, env.action_high]))
    switcher = safechem_core.create("switcher", "peak-window")
    backup = safechem_core.create("backup", backup_name)
    # no wall-clock step budget: on a loaded machine a late step would hand over to the
    # backup, and a simulated evaluation should depend on the policy, not on the CPU's load
    timing = {"step_budget_s": None, "backup_budget_s": None}
    unshielded = safechem_core.Shield(estimator, switcher, backup, thresholds=None, **timing)
    # calibration and test episodes never overlap each other nor the demos' seeds
    calib_seeds = [10_000 + args.seed * 1_000 + i for i in range(args.calibration)]
    test_seeds = [20_000 + args.seed * 1_000 + i for i in range(args.episodes)]
    calib = run_episodes(env, unshielded, calib_seeds)
    ok = [s for s, good in zip(calib.sigma2, calib.success) if good and len(s)]
    source = f"{len(ok)}/{len(calib_seeds)} successful calibration episodes"
    if not ok:
        # a policy too weak to succeed on its own (a tiny run): the variance along held-out
        # demonstrations stands in, the states a successful episode passes through
        ok = [replay_sigma2(estimator, d.obs) for d in held_out]
        source = f"no calibration episode succeeded: {len(ok)} held-out demos"
    thresholds = safechem_core.create("calibrator", "kde").calibrate(
        np.concatenate(ok), (0.9, 0.95, 0.99), estimator.estimator_key
    )
    shielded = safechem_core.Shield(
        estimator, switcher, backup, thresholds, quantile=args.quantile, **timing
    )
    rows = []
    for name, shield in (("policy alone", unshielded), ("policy + shield", shielded)):
        ep = run_episodes(env, shield, test_seeds)
        rows.append({
            "run": name, "success": ep.success.mean(), "violations": ep.violation.mean(),
            "intervention": ep.intervened.mean(),
        })  # fmt: skip
    env.close()
    what = (
        f"{args.members} members"
        if args.wrap == "ensemble"
        else f"1 policy x {args.samples} samples"
    )
    print(f"{args.sim}/{task}, {len(demos)} demos, {what}, {len(test_seeds)} test episodes; "
          f"thresholds (q = {args.quantile}) from {source}")  # fmt: skip
    print(f"{'':18}{'success':>9}{'violations':>12}{'intervention':>14}")
    for r in rows:
        print(f"{r['run']:18}{r['success']:9.0%}{r['violations']:12.0%}{r['intervention']:14.0%}")
    return rows


if __name__ == "__main__":
    main()
