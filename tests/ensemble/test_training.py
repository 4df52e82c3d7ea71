"""Training: the strategies agree, subsets and normalisation are right, and it learns."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safechem_core.datasets import read_robomimic  # noqa: E402
from safechem_core.ensemble import BcRnnEnsemble, train_config, train_ensemble  # noqa: E402
from safechem_core.ensemble.checkpoint import load_checkpoint  # noqa: E402
from tests.ensemble.ensemble_helpers import write_synthetic  # noqa: E402

TINY = {
    "features": "raw",  # these tests check the mechanics on the raw observation
    "valid_every": 1,
    "hidden_dim": 8,
    "n_modes": 2,
    "n_members": 3,
    "epochs": 2,
    "steps_per_epoch": 3,
    "batch_size": 8,
    "seq_length": 6,
    "num_threads": 1,
    "action_frame": "absolute",  # the checks below use the recorded actions
    "subset_fraction": 0.25,
}


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path, _ = write_synthetic(
        tmp_path_factory.mktemp("ds") / "small.hdf5", n_demos=24, length=12, n_valid=4
    )
    return path


def _tensors(path: Path) -> dict:
    ckpt, _ = load_checkpoint(path)
    return ckpt.tensors


def test_sequential_and_grouped_train_the_same_ensemble(
    small_dataset: Path, tmp_path: Path
) -> None:
    out = {}
    for strategy in ("sequential", "grouped"):
        cfg = train_config("quick", strategy=strategy, **TINY)
        res = train_ensemble(small_dataset, cfg, tmp_path / f"{strategy}.pt")
        assert res.strategy == strategy
        out[strategy] = _tensors(res.checkpoint)
    for name, value in out["sequential"].items():
        torch.testing.assert_close(
            out["grouped"][name],
            value,
            atol=2e-5,
            rtol=1e-4,
            msg=f"tensor {name} differs between strategies",
        )


@pytest.mark.slow
def test_processes_strategy_trains_the_same_ensemble(small_dataset: Path, tmp_path: Path) -> None:
    seq = train_ensemble(
        small_dataset, train_config("quick", strategy="sequential", **TINY), tmp_path / "seq.pt"
    )
    par = train_ensemble(
        small_dataset,
        train_config("quick", strategy="processes", n_workers=2, **TINY),
        tmp_path / "par.pt",
    )
    a, b = _tensors(seq.checkpoint), _tensors(par.checkpoint)
    for name in a:
        torch.testing.assert_close(b[name], a[name], atol=1e-6, rtol=1e-6)
    assert [r["train_nll"] for r in par.final()] == pytest.approx(
        [r["train_nll"] for r in seq.final()], rel=1e-5
    )


def test_subsets_normalisation_logs_and_identity(small_dataset: Path, tmp_path: Path) -> None:
    cfg = train_config("quick", strategy="sequential", **TINY)
    res = train_ensemble(small_dataset, cfg, tmp_path / "ens.pt")
    ckpt, digest = load_checkpoint(res.checkpoint)
    assert digest == res.content_hash
    ds = read_robomimic(small_dataset)
    train_names = ds.masks["train"]
    subsets = ckpt.meta["member_demos"]
    assert len(subsets) == 3
    for names in subsets:  # 25 % of the 20 train demos, no valid demo, no repeats
        assert len(names) == 5 and len(set(names)) == 5 and set(names) <= set(train_names)
    assert len({tuple(s) for s in subsets}) == 3  # each member its own subset
    again = train_ensemble(small_dataset, cfg, tmp_path / "again.pt")
    assert load_checkpoint(again.checkpoint)[0].meta["member_demos"] == subsets
    train_obs = np.concatenate([ep.obs for ep in ds.split("train")])
    np.testing.assert_allclose(ckpt.tensors["obs_mean"].numpy(), train_obs.mean(0), atol=1e-5)
    np.testing.assert_allclose(
        ckpt.tensors["act_std"].numpy(),
        np.concatenate([e.actions for e in ds.split("train")]).std(0),
        rtol=1e-5,
    )
    assert ckpt.meta["dataset"]["sha256"] == ds.sha256
    assert ckpt.meta["dataset"]["n_valid"] == 4
    rows = list(csv.DictReader(open(res.log_dir / "member_02.csv", encoding="utf-8")))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert all(np.isfinite(float(r["valid_nll"])) for r in rows)
    summary = json.loads((res.log_dir / "summary.json").read_text())
    assert summary["content_hash"] == res.content_hash and len(summary["final"]) == 3


def test_same_seed_same_weights(small_dataset: Path, tmp_path: Path) -> None:
    cfg = train_config("quick", strategy="sequential", **TINY)
    a = _tensors(train_ensemble(small_dataset, cfg, tmp_path / "a.pt").checkpoint)
    b = _tensors(train_ensemble(small_dataset, cfg, tmp_path / "b.pt").checkpoint)
    c = _tensors(
        train_ensemble(
            small_dataset, cfg.model_copy(update={"seed": 1}), tmp_path / "c.pt"
        ).checkpoint
    )
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["w0"], c["w0"])


def _r2(pred: np.ndarray, truth: np.ndarray) -> float:
    """Mean over action components of 1 - SS_res / SS_tot."""
    ss_res = ((pred - truth) ** 2).sum(axis=0)
    ss_tot = ((truth - truth.mean(axis=0)) ** 2).sum(axis=0)
    return float(np.mean(1.0 - ss_res / ss_tot))


@pytest.mark.slow
def test_quick_ensemble_learns_a_smooth_policy_and_is_unsure_far_away(tmp_path: Path) -> None:
    path, eps = write_synthetic(tmp_path / "smooth.hdf5", n_demos=400, length=25, n_valid=20)
    cfg = train_config(
        "quick",
        # the mechanics on a small synthetic task: the network and batch the quick preset had
        # until 2026-12-18, in this process (the preset's own are sized for the lift demos)
        hidden_dim=64,
        batch_size=64,
        strategy="sequential",
        # 3 members (the spread needs a few, not the preset's 5) on 8-step windows: less than
        # half the work of 5 on 16, about the same margins on this seed (held-out R2 0.913,
        # 0.916 with 5 on 16; far/held-out variance 5.3x with both)
        n_members=3,
        seq_length=8,
        epochs=8,
        steps_per_epoch=40,
        lr=3e-3,
        num_threads=1,
        action_frame="absolute",
        features="raw",  # the synthetic policy reads the raw observation (its quaternion too)
    )
    res = train_ensemble(path, cfg, tmp_path / "smooth.pt")
    est = BcRnnEnsemble.load(res.checkpoint, device="cpu")
    held = eps[-20:]  # mask/valid: never trained on
    obs = np.stack([e.obs for e in held], axis=1)  # (T, N, 29)
    truth = np.stack([e.actions for e in held], axis=1)
    est.reset(n_envs=obs.shape[1])
    inside = [est.predict(o) for o in obs]
    pred = np.stack([o.action for o in inside])
    r2 = _r2(pred.reshape(-1, 8), truth.reshape(-1, 8))
    # far outside the data: every coordinate pushed 6 units (several data stds) outwards
    est.reset(n_envs=obs.shape[1])
    outside = [est.predict(o + 6.0 * np.sign(o)) for o in obs]
    var_in = np.mean([o.sigma2[:, :7].mean() for o in inside])
    var_out = np.mean([o.sigma2[:, :7].mean() for o in outside])
    print(
        f"held-out R2 {r2:.3f}; variance far/held-out {var_out / var_in:.1f}x "
        f"({var_out:.3g} vs {var_in:.3g}); trained in {res.seconds:.1f} s"
    )
    assert r2 >= 0.9
    assert var_out >= 3.0 * var_in


def test_a_workers_progress_is_batched_and_adds_up(monkeypatch: pytest.MonkeyPatch) -> None:
    from safechem_core.ensemble import strategies

    sent: list[tuple[int, int, float]] = []

    class Queue:
        def put(self, item: tuple[int, int, float]) -> None:
            sent.append(item)

    clock = iter([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    monkeypatch.setattr(strategies.time, "perf_counter", lambda: next(clock))
    report = strategies._Batched(Queue())  # created at t = 0
    for member, loss in [(0, 1.0), (0, 0.9), (1, 2.0)]:  # t = 0.1, 0.2, 0.3: under 0.25 s
        report(member, 1, loss)
    assert sent == [(0, 2, 0.9), (1, 1, 2.0)]  # sent at t = 0.3, each with its latest loss
    report(1, 1, 1.5)  # t = 0.5 (0.4 was the send): kept
    report.flush()
    assert sent[2:] == [(1, 1, 1.5)]
    assert sum(n for _, n, _ in sent) == 4


@pytest.mark.parametrize(
    ("members", "cores", "workers"),
    [(5, 2, 5), (4, 2, 2), (15, 2, 3), (3, 2, 3), (5, 16, 5), (10, 4, 5), (5, 1, 1), (1, 8, 1)],
)
def test_members_are_spread_so_no_core_idles_at_the_end(
    members: int, cores: int, workers: int
) -> None:
    from safechem_core.ensemble.strategies import balanced_workers

    w = balanced_workers(members, cores)
    assert w == workers
    # no worker count finishes sooner (in member-trainings of wall time), and none fewer as soon
    wall = [-(-members // k) * max(1.0, k / cores) for k in range(1, members + 1)]
    assert wall[w - 1] == min(wall) and min(wall) < min(wall[: w - 1], default=float("inf"))


@pytest.mark.parametrize(
    ("cores", "workers", "num_threads", "threads"),
    [(2, 1, 1, 1), (2, 1, None, 2), (16, 2, 4, 4), (16, 2, None, 8), (2, 5, 1, 1), (8, 2, 16, 4)],
)
def test_a_training_worker_gets_its_share_of_the_cores_capped_by_num_threads(
    cores: int, workers: int, num_threads: int | None, threads: int
) -> None:
    from safechem_core.ensemble.strategies import worker_threads

    assert worker_threads(cores, workers, num_threads) == threads
