"""Checkpoint selection by validation rollouts: the rule, the copy, and real rollouts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

from safechem_core.errors import ConfigError
from safechem_core.pipeline import selection as sel
from tests.ensemble.ensemble_helpers import random_checkpoint


def _score(path: Path, successes: int, violations: int) -> sel.CandidateScore:
    return sel.CandidateScore(str(path), f"h-{path.name}", None, 10, successes, violations, None)


@pytest.fixture
def candidates(tmp_path: Path) -> list[Path]:
    paths = []
    for i in range(3):
        ckpt, _ = random_checkpoint(n_members=2, hidden=4, seed=i)
        path = tmp_path / f"c{i}.pt"
        ckpt.save(path)
        paths.append(path)
    return paths


@pytest.mark.parametrize(
    ("table", "chosen"),
    [
        ([(3, 2), (3, 1), (2, 0)], 1),  # most successes, then fewest violations
        ([(1, 0), (4, 9), (2, 0)], 1),  # successes first, whatever the violations
        ([(2, 1), (2, 1), (2, 1)], 2),  # a full tie: the later (longer-trained) candidate
    ],
)
def test_the_rule(
    candidates: list[Path],
    monkeypatch: pytest.MonkeyPatch,
    table: list[tuple[int, int]],
    chosen: int,
) -> None:
    scores = {str(p): _score(p, *row) for p, row in zip(candidates, table)}
    seen: list[list[int]] = []

    def fake(path, simulator, task, seeds, **kw):  # type: ignore[no-untyped-def]
        seen.append(list(seeds))
        return scores[str(path)]

    monkeypatch.setattr(sel, "score_checkpoint", fake)
    result = sel.select_by_rollouts(candidates, "mujoco", "lift", episodes=5, seed=77)
    assert result.chosen.path == str(candidates[chosen])
    assert seen == [[77, 78, 79, 80, 81]] * 3  # every candidate on the same seeds


def test_the_candidates_are_read_as_the_pipeline_reads_its_estimator(
    candidates: list[Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    readings: list[dict[str, object]] = []

    def fake(path, simulator, task, seeds, **kw):  # type: ignore[no-untyped-def]
        readings.append(sel.reading_of(kw.get("reading")))
        return _score(path, 1, 0)

    monkeypatch.setattr(sel, "score_checkpoint", fake)
    pipeline_estimator = {"checkpoint": "run/checkpoints/lift.pt", "n_members": 1,
                          "gripper_vote_m": 0.045, "precision": "bfloat16"}  # fmt: skip
    result = sel.select_by_rollouts(
        candidates, "mujoco", "lift", episodes=2, reading=pipeline_estimator
    )
    expected = {"device": "cpu", "hidden_reset": "never", "gripper_vote_m": 0.045,
                "precision": "bfloat16"}  # fmt: skip
    assert readings == [expected] * 3  # every member, never the pipeline's checkpoint path
    record = result.as_dict()
    assert record["reading"] == expected and record["gripper_vote_m"] == 0.045


def test_a_candidate_is_loaded_with_the_reading(
    candidates: list[Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    from safechem_core.ensemble.estimator import BcRnnEnsemble

    loaded: list[dict[str, object]] = []

    class Stop(Exception):
        pass

    def fake_load(path, settings=None, **fields):  # type: ignore[no-untyped-def]
        loaded.append(fields)
        raise Stop

    monkeypatch.setattr(BcRnnEnsemble, "load", fake_load)
    with pytest.raises(Stop):
        sel.score_checkpoint(candidates[0], "toy", "toy", [0], reading={"precision": "int8"})
    assert loaded == [{"device": "cpu", "hidden_reset": "never", "precision": "int8"}]


def test_the_chosen_one_is_copied_with_the_scores(candidates: list[Path], tmp_path: Path) -> None:
    scores = [_score(p, s, 0) for p, s in zip(candidates, (1, 5, 2))]
    result = sel.Selection(scores[1], scores, "mujoco", "lift", list(range(10)))
    out = sel.write_selection(result, tmp_path / "out" / "best.pt")
    assert out.read_bytes() == candidates[1].read_bytes()
    record = json.loads((tmp_path / "out" / "best.selection.json").read_text())
    assert record["chosen"]["path"] == str(candidates[1])
    assert [c["successes"] for c in record["candidates"]] == [1, 5, 2]
    with pytest.raises(ConfigError, match=r"c1\.pt"):  # never over a candidate
        sel.write_selection(result, candidates[1])


def test_candidates_are_the_snapshots_then_the_checkpoint(tmp_path: Path) -> None:
    ckpt, _ = random_checkpoint(n_members=2, hidden=4)
    final = tmp_path / "e.pt"
    ckpt.save(final)
    assert sel.candidates_of(final) == [final]
    for epoch in (20, 10):
        ckpt.save(tmp_path / "e.snapshots" / f"epoch_{epoch:04d}.pt")
    names = [p.name for p in sel.candidates_of(final)]
    assert names == ["epoch_0010.pt", "epoch_0020.pt", "e.pt"]
    with pytest.raises(ConfigError, match="not a file"):
        sel.candidates_of(tmp_path / "missing.pt")


@pytest.mark.sim
def test_real_rollouts_are_scored(candidates: list[Path]) -> None:
    pytest.importorskip("mujoco")
    result = sel.select_by_rollouts(candidates[:2], "mujoco", "lift", episodes=2, n_envs=2)
    assert [s.episodes for s in result.scores] == [2, 2]
    for s in result.scores:  # an untrained ensemble: outcomes counted, none succeeds
        assert s.successes == 0 and 0 <= s.violations <= 2
        assert len(s.content_hash) == 64
    assert result.chosen is result.scores[1]  # a tie: the later candidate


@pytest.mark.sim
@pytest.mark.slow
def test_the_demo_trains_snapshots_and_keeps_the_selected_one(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from safechem_core.pipeline.demo import DemoSizes, make_demos_and_train
    from safechem_core.pipeline.run_dir import RunDir

    run = RunDir(tmp_path / "run")
    sizes = DemoSizes(demos=4, members=2, epochs=2, select_episodes=2)
    assert sizes.train_overrides()["snapshot_every"] == 1  # four snapshots at most: 2 // 4 -> 1
    said: list[str] = []
    reading = {"checkpoint": "ignored.pt", "precision": "bfloat16"}  # the pipeline's estimator
    make_demos_and_train(run, "mujoco", ["lift"], sizes, said.append, False, reading)
    ckpts = tmp_path / "run" / "checkpoints"
    record = json.loads((ckpts / "lift.selection.json").read_text())
    assert record["reading"]["precision"] == "bfloat16"  # chosen as the pipeline will run it
    names = [Path(c["path"]).name for c in record["candidates"]]
    assert names == ["epoch_0001.pt", "lift.trained.pt"]
    assert (ckpts / "lift.pt").read_bytes() == Path(record["chosen"]["path"]).read_bytes()
    assert record["seeds"][0] == sel.DEFAULT_SEED and record["n_seeds"] == 2
    assert any(line.startswith("select: successes") for line in said)
    stage = run.manifest().stages["train:lift"]
    assert {"checkpoints/lift.trained.pt", "checkpoints/lift.pt"} <= set(stage.artifacts)
