"""The matched random trigger counts every hand-over: one the shield's envelope (or a fault)
makes in an episode with no switch of its own scheduled costs the trigger a scheduled switch
that has not fired, so the envelope's hand-overs do not come on top of the shield's count."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from safechem_core.pipeline.baselines import ScheduledSwitcher, TriggerPolicy, withdraw_seed

SIG = np.zeros((2, 7))
THETA = np.ones(7)


def _fires(sw: ScheduledSwitcher, steps: int = 30) -> np.ndarray:
    """Step the switcher `steps` times; which envs switched."""
    out = np.zeros(sw._steps.size, dtype=bool)
    for _ in range(steps):
        out |= sw.update(SIG, THETA).switch
    return out


def test_an_unscheduled_hand_over_withdraws_a_switch_of_a_seed_not_started_yet() -> None:
    sw = ScheduledSwitcher({1: 5, 2: 7, 3: -1, 4: 9}, withdraw_seed=0)
    sw.reset(n_envs=2)
    sw.assign({0: 3, 1: 1})  # seed 3: no switch scheduled; seed 1: at step 5
    sw.handed_over(np.array([0]))  # the envelope hands seed 3's episode over
    assert sw.withdrawn == 1
    assert _fires(sw).tolist() == [False, True]  # seed 1's own switch still fires
    sw.reset(mask=np.array([True, True]))
    sw.assign({0: 2, 1: 4})
    assert _fires(sw).sum() == 1  # one of seeds 2 and 4 gave its switch up


def test_a_hand_over_before_the_episodes_own_step_costs_nothing_else() -> None:
    sw = ScheduledSwitcher({1: 20, 2: 7}, withdraw_seed=0)
    sw.reset(n_envs=1)
    sw.assign({0: 1})
    sw.handed_over(np.array([0]))  # before step 20: that switch is used up, no other
    assert sw.withdrawn == 0
    assert not _fires(sw).any()
    sw.reset(mask=np.array([True]))
    sw.assign({0: 2})
    assert _fires(sw).all()


def test_with_no_seed_left_a_running_episodes_switch_is_withdrawn() -> None:
    sw = ScheduledSwitcher({1: -1, 2: 15}, withdraw_seed=0)
    sw.reset(n_envs=2)
    sw.assign({0: 1, 1: 2})
    sw.handed_over(np.array([0]))
    assert sw.withdrawn == 1 and not _fires(sw).any()


def test_a_scheduled_switch_that_fired_is_not_a_hand_over_of_its_own() -> None:
    sw = ScheduledSwitcher({1: 0, 2: 4}, withdraw_seed=0)
    sw.reset(n_envs=1)
    sw.assign({0: 1})
    assert sw.update(SIG[:1], THETA).switch.all()
    sw.handed_over(np.array([0]))
    assert sw.withdrawn == 0


def test_the_withdrawals_are_seeded() -> None:
    def drawn(seed: int) -> list[int]:
        sw = ScheduledSwitcher({s: 3 for s in range(1, 40)} | {0: -1}, withdraw_seed=seed)
        sw.reset(n_envs=1)
        sw.assign({0: 0})
        sw.handed_over(np.array([0]))
        return [s for s, step in sw._pending.items() if step < 0]

    assert drawn(7) == drawn(7)
    assert len({tuple(drawn(k)) for k in range(8)}) > 1
    spec = {"task": "lift", "size": 5, "quantile": 0.95, "group": 0}
    assert withdraw_seed(spec) == withdraw_seed(dict(spec, simulator="other"))
    assert withdraw_seed(spec) != withdraw_seed(dict(spec, group=1))


class _EnvelopeShield:
    """A Shield stand-in: hands env 0 over at step 2 (as its envelope would); env 1 learned."""

    def __init__(self, switcher: ScheduledSwitcher) -> None:
        self.switcher = switcher
        self.t = 0

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        self.switcher.reset(n_envs=n_envs, mask=mask)
        self.t = 0

    def step(self, obs: np.ndarray, state: object) -> tuple[np.ndarray, SimpleNamespace]:
        dec = self.switcher.update(SIG, THETA)
        switched = dec.switch.copy()
        switched[0] |= self.t >= 2
        self.t += 1
        info = SimpleNamespace(
            estimator_time_s=0.0, sigma2=SIG, member_actions=None, switched=switched,
            switch_step=np.where(switched, self.t - 1, -1), fault=[None, None],
        )  # fmt: skip
        return np.zeros((2, 8)), info


def test_the_trigger_policy_reports_the_shields_own_hand_overs() -> None:
    sw = ScheduledSwitcher({10: -1, 11: 25, 12: 6, 13: 8}, withdraw_seed=1)
    policy = TriggerPolicy(_EnvelopeShield(sw), sw)
    policy.reset(n_envs=2, seeds={0: 10, 1: 11})
    for _ in range(5):
        policy.step(np.zeros((2, 29)), None)
    assert sw.withdrawn == 1  # env 0 (no switch scheduled) was handed over by the "envelope"
    assert len([s for s in (12, 13) if sw._pending[s] < 0]) == 1
    for _ in range(5):  # the same hand-over is not counted twice
        policy.step(np.zeros((2, 29)), None)
    assert sw.withdrawn == 1


def test_the_trigger_table_shows_both_paired_differences_with_their_intervals() -> None:
    import json
    from pathlib import Path

    from safechem_core.pipeline.config import EvaluationReport
    from safechem_core.pipeline.outputs import trigger_table

    path = Path(__file__).resolve().parents[2] / "docs" / "results" / "cpu_recipe_9k"
    data = json.loads((path / "random_all_hand_overs/pick_place_pipeline/report.json").read_text())
    head, body = trigger_table(EvaluationReport.model_validate(data))
    row = dict(zip(head, body[0]))
    assert row["difference (points) [95 %]"] == "+2.0 [-1.3, +5.3]"
    assert row["violation difference (points) [95 %]"] == "-2.7 [-5.3, -0.7]"
    assert row["interventions shield / random %"] == "22 / 27"


def test_one_seed_group_shows_its_mean_without_a_spread() -> None:
    import json
    from pathlib import Path

    from safechem_core.pipeline.config import EvaluationReport
    from safechem_core.pipeline.outputs import paper_tables

    results = Path(__file__).resolve().parents[2] / "docs" / "results" / "cpu_recipe_fine"

    def cells(run: str) -> list[str]:
        data = json.loads((results / run / "report.json").read_text())
        tables = paper_tables(EvaluationReport.model_validate(data))
        return [str(c) for _, body in tables.values() for row in body for c in row[1:]]

    one = cells("pybullet_insertion_novel_pipeline")  # 1 x 50 test episodes a row
    assert "64.0" in one and not any("±" in c for c in one)
    three = cells("insertion_pipeline")  # 3 x 50
    assert any(" ± " in c for c in three)
