"""One CLI vocabulary: the same flag for the same thing on every command, the old spellings as
deprecated aliases that still work and warn, defaults in every --help, --json that parses,
progress bars only on a terminal (or --progress), bad input exits 2 without a traceback."""

from __future__ import annotations

import argparse
import io
import json
import logging
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from safechem_core.cli import build_parser, main
from safechem_core.cli.common import DeprecatedAlias, HelpFormatter, resolve_aliases
from safechem_core.errors import ConfigError
from safechem_core.plugins import PluginHost, set_host
from tests.cli.cli_helpers import run_cli
from tests.run_helpers import copy_run

SMALL = ["--rollout-episodes", "20", "--groups", "1", "--episodes", "4", "--n-envs", "4",
         "--quantiles", "none,0.9", "--no-progress"]  # fmt: skip


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


# --- defaults in --help ---------------------------------------------------------------------


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_help_shows_the_defaults(command: str) -> None:
    parser = _subparsers()[command]
    assert issubclass(parser.formatter_class, HelpFormatter)
    text = "".join(parser.format_help().split())  # argparse wraps lines, even at hyphens
    for action in parser._actions:
        default = action.default
        if (
            not action.option_strings
            or action.help in (None, argparse.SUPPRESS)
            or default in (None, False, [], argparse.SUPPRESS)
            or isinstance(action, DeprecatedAlias)
        ):
            continue
        assert f"(default:{default})".replace(" ", "") in text, (command, action.option_strings)


def test_flags_that_default_to_the_config_name_the_field_and_its_default() -> None:
    text = " ".join(_subparsers()["evaluate"].format_help().split())
    assert "(config: evaluation.n_groups, default: 3)" in text
    assert "(config: evaluation.sizes, default: 1,5,10,15)" in text
    assert "(default: None)" not in text


# --- the old spellings ----------------------------------------------------------------------

ALIASES = [
    (["collect-demos", "--out", "x.hdf5"], "--sim", "mujoco", "sims", "--sims"),
    (["collect-demos", "--out", "x.hdf5"], "--task", "lift", "tasks", "--tasks"),
    (["collect-demos", "--out", "x.hdf5"], "-n", 7, "demos", "--demos"),
    (["demo"], "--sim", "toy", "sims", "--sims"),
    (["demo"], "--rollouts", 9, "rollout_episodes", "--rollout-episodes"),
    (["export", "--format", "lerobot", "a.hdf5", "out"], "--task", "pick", "task_text",
     "--task-text"),
    (["calibrate", "ro.npz"], "--checkpoint-hash", "abc", "estimator_key", "--estimator-key"),
    (["demo"], "--thresholds", "none,0.9", "sweep_quantiles", "--quantiles"),
    (["evaluate", "run"], "--thresholds", "0.95", "sweep_quantiles", "--quantiles"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "old", "value", "dest", "new"), ALIASES)
def test_an_old_spelling_still_works_and_warns(
    argv: list[str], old: str, value: Any, dest: str, new: str, caplog: pytest.LogCaptureFixture
) -> None:
    args = build_parser().parse_args([*argv, old, str(value)])
    with caplog.at_level(logging.WARNING, logger="safechem"):
        resolve_aliases(args)
    assert getattr(args, dest) == value
    (record,) = [r for r in caplog.records if "deprecated" in r.getMessage()]
    assert record.levelno == logging.WARNING
    assert record.getMessage().startswith(f"{old} is deprecated; use {new}")


def test_the_new_spelling_gives_the_same_namespace() -> None:
    old = build_parser().parse_args(["demos", "--sim", "mujoco", "--task", "lift", "-n", "3",
                                     "--out", "x.hdf5"])  # fmt: skip
    resolve_aliases(old)
    new = build_parser().parse_args(["collect-demos", "--sims", "mujoco", "--tasks", "lift",
                                     "--demos", "3", "--out", "x.hdf5"])  # fmt: skip
    resolve_aliases(new)
    keep = lambda ns: {  # noqa: E731
        k: v for k, v in vars(ns).items() if not k.startswith("_") and k != "command"
    }
    assert keep(old) == keep(new)
    assert (old.command, new.command) == ("demos", "collect-demos")


def test_the_old_command_name_still_works_and_warns(caplog: pytest.LogCaptureFixture) -> None:
    args = build_parser().parse_args(["demos", "--sims", "toy", "--out", "x.hdf5"])
    with caplog.at_level(logging.WARNING, logger="safechem"):
        resolve_aliases(args)
    (record,) = [r for r in caplog.records if "deprecated" in r.getMessage()]
    assert "the command 'demos' is deprecated; use 'collect-demos'" in record.getMessage()


def test_old_and_new_spellings_that_disagree_are_refused() -> None:
    args = build_parser().parse_args(["demo", "--sim", "toy", "--sims", "pybullet"])
    with pytest.raises(ConfigError, match="--sim toy and --sims pybullet disagree"):
        resolve_aliases(args)


@pytest.mark.slow
@pytest.mark.usefixtures("host")
def test_an_old_spelling_runs_end_to_end_and_the_warning_reaches_stderr(
    toy_run: tuple[Path, dict[str, Any]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the toy run's demo again, with the old spellings: every stage finds its work current,
    # so they set exactly what --sims and --rollout-episodes set
    run = copy_run(toy_run[0], tmp_path / "run")
    config, report = (run / "config.json").read_bytes(), (run / "evaluation" / "report.json")
    before = report.read_bytes()
    small = ["--rollouts", "20", *SMALL[2:]]
    capsys.readouterr()
    assert main(["demo", "--sim", "toy", "--out", str(run), *small]) == 0
    assert (run / "config.json").read_bytes() == config and report.read_bytes() == before
    err = capsys.readouterr().err
    assert "WARNING safechem.cli: --sim is deprecated; use --sims" in err
    assert "--rollouts is deprecated; use --rollout-episodes" in err
    # -q silences it, like every other SDK warning (a quick refusal is enough to see that)
    assert main(["-q", "demo", "--sim", "toy", "--sizes", "1,x"]) == 2
    assert "deprecated" not in capsys.readouterr().err


# --- bad input: exit 2, one message, no traceback --------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("demo", "--sims", "toy,mujoco"), "demo --sims 'toy,mujoco'"),
        (("demo", "--sim", "toy", "--sims", "pybullet"), "Fix: pass --sims only"),
        (("collect-demos", "--sims", "mujoco,pybullet", "--tasks", "lift", "--demos", "1", "--out",
          "x.hdf5"), "demos needs exactly one simulator"),
        (("collect-demos", "--sims", "mujoco", "--tasks", "lift", "--out", "x.hdf5"),
         "--demos N"),
        (("bridge-listen", "--duration", "1"), "Fix: --port PORT"),
        (("demo", "--progress", "--no-progress"), "not allowed with argument"),
    ],
)  # fmt: skip
def test_bad_input_exits_2_naming_the_flag_value_and_fix(
    argv: Any,
    says: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)  # were a refusal to write anything, it would land here
    out = run_cli(capsys, *argv)  # in process; a real process's exit: tests/cli/test_doors.py
    assert out.returncode == 2, out.stderr
    assert says in out.stderr
    assert "Traceback" not in out.stderr + out.stdout


def test_demo_sims_toy_mixed_names_the_flag_the_value_and_the_fix(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["demo", "--sims", "mujoco,toy", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--sims 'mujoco,toy'" in err and "Fix: --sims toy" in err


# --- --json -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, Any]]]:
    """One toy demo run, made with --json (its stdout is returned parsed)."""
    run = tmp_path_factory.mktemp("vocab") / "run"
    previous = set_host(PluginHost(entrypoints=False, builtins=True))
    try:
        buf = io.StringIO()
        saved, sys.stdout = sys.stdout, buf
        try:
            rc = main(["demo", "--sims", "toy", "--out", str(run), *SMALL, "--json"])
        finally:
            sys.stdout = saved
        assert rc == 0
        yield run, json.loads(buf.getvalue())
    finally:
        set_host(previous)


@pytest.mark.slow
def test_demo_json_is_the_only_thing_on_stdout(toy_run: tuple[Path, dict[str, Any]]) -> None:
    run, record = toy_run
    assert record["run_dir"] == str(run) and record["complete"] is True
    assert Path(record["report_html"]).is_file()
    assert record["report"]["simulators"] == ["toy"] and record["report"]["rows"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "{run}", "--json", "--no-progress"],
        ["report", "{run}", "--json"],
        ["calibrate", "{run}", "--grid", "--json"],
        ["compare", "{run}", "--source", "toy", "--sims", "toy", "--json", "--no-progress"],
        ["rollouts", "--out", "{run}", "--json", "--no-progress"],
        ["calibrate", "{run}/rollouts/toy/toy/m5.hdf5", "--out", "{tmp}/t.json", "--json"],
        ["version", "--json"],
        ["plugins", "--json"],
        ["plugins", "show", "switcher", "peak-window", "--json"],
    ],
)
@pytest.mark.usefixtures("host")
def test_json_output_parses(
    argv: list[str],
    toy_run: tuple[Path, dict[str, Any]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    run, _ = toy_run
    capsys.readouterr()
    filled = [a.format(run=run, tmp=tmp_path) for a in argv]
    assert main(filled) == 0
    parsed = json.loads(capsys.readouterr().out)
    assert parsed


@pytest.mark.slow
@pytest.mark.usefixtures("host")
def test_evaluate_json_matches_the_report_file(
    toy_run: tuple[Path, dict[str, Any]], capsys: pytest.CaptureFixture[str]
) -> None:
    run, _ = toy_run
    capsys.readouterr()
    assert main(["evaluate", str(run), "--json", "--no-progress"]) == 0
    record = json.loads(capsys.readouterr().out)
    on_disk = json.loads((run / "evaluation" / "report.json").read_text())
    assert record["report"]["rows"] == on_disk["rows"]


# --- evaluate does not rewrite what it does not use ------------------------------------------


@pytest.mark.slow
@pytest.mark.usefixtures("host")
def test_evaluate_config_keeps_the_fields_it_does_not_use(
    toy_run: tuple[Path, dict[str, Any]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = copy_run(toy_run[0], tmp_path / "run")  # this test's own: it changes the config
    before = json.loads((run / "config.json").read_text())
    other = {**before, "rollouts": {**before["rollouts"], "n_episodes": 999},
             "calibrator": {"name": "conformal", "config": {}},
             "evaluation": {**before["evaluation"], "n_traces": 1}}  # fmt: skip
    cfg = tmp_path / "other.yaml"
    cfg.write_text(json.dumps(other), encoding="utf-8")  # JSON is YAML
    capsys.readouterr()
    assert main(["evaluate", str(run), "--config", str(cfg), "--no-progress"]) == 0
    err = capsys.readouterr().err
    after = json.loads((run / "config.json").read_text())
    assert after["rollouts"] == before["rollouts"] and after["calibrator"] == before["calibrator"]
    assert after["evaluation"]["n_traces"] == 1  # what evaluate uses is taken
    assert "rollouts is fixed by the run's earlier stages" in err
    assert "calibrator is fixed by the run's earlier stages" in err


# --- progress bars --------------------------------------------------------------------------


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


@pytest.mark.parametrize(
    ("flags", "tty", "drawn"),
    [
        ([], True, True),
        ([], False, False),
        (["--progress"], False, True),
        (["--no-progress"], True, False),
    ],
)
def test_bars_only_on_a_terminal_unless_forced(
    flags: list[str], tty: bool, drawn: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    from safechem_core.cli.common import show_progress
    from safechem_core.pipeline.progress_bar import Bar

    stream = _Stream(tty)
    monkeypatch.setattr(sys, "stderr", stream)
    args = build_parser().parse_args(["evaluate", "run", *flags])
    show = show_progress(args)
    assert show is drawn
    bar = Bar(3, "evaluate", show, force=show)
    bar()
    bar.close()
    assert ("evaluate" in stream.getvalue()) is drawn


# --- --config / --set on train and bridge-listen ------------------------------------------


def test_train_takes_a_yaml_config_and_dotted_set_applied_last(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from safechem_core.cli.train_cmd import build_config

    f = tmp_path / "t.yaml"
    f.write_text("hidden_dim: 16\nn_modes: 3\n", encoding="utf-8")
    args = build_parser().parse_args(["train", "--dataset", "d.hdf5", "--out", "e.pt",
                                      "--config", str(f), "--members", "2",
                                      "--set", "n_modes=2"])  # fmt: skip
    cfg = build_config(args)
    assert (cfg.hidden_dim, cfg.n_modes, cfg.n_members) == (16, 2, 2)


def test_bridge_listen_takes_a_config_file_and_set(tmp_path: Path) -> None:
    from safechem_core.cli.bridge_cmd import _config

    f = tmp_path / "b.json"
    f.write_text('{"port": 9001, "timeout_s": 0.5}', encoding="utf-8")
    args = build_parser().parse_args(["bridge-listen", "--config", str(f), "--set",
                                      "timeout_s=0.25"])  # fmt: skip
    cfg = _config(args)
    assert (cfg.port, cfg.timeout_s, cfg.host) == (9001, 0.25, "127.0.0.1")
    args = build_parser().parse_args(["bridge-listen", "--config", str(f), "--port", "9002"])
    assert _config(args).port == 9002  # a flag beats the file


# --- --config / --set on demos ---------------------------------------------------------------


def test_demos_settings_are_defaults_then_config_then_flags_then_set(tmp_path: Path) -> None:
    from safechem_core.cli.demos_cmd import settings

    f = tmp_path / "demos.yaml"
    f.write_text("simulator: toy\ntask: toy\nn_demos: 2\nseed: 5\npolicy: toy\n", encoding="utf-8")
    args = build_parser().parse_args(["collect-demos", "--out", "x.hdf5", "--config", str(f),
                                      "--seed", "7", "--set", "n_envs=2"])  # fmt: skip
    cfg = settings(args)
    assert (cfg.simulator, cfg.n_demos, cfg.seed, cfg.n_envs, cfg.workers) == ("toy", 2, 7, 2, 1)


@pytest.mark.usefixtures("host")
def test_demos_from_a_config_file_with_json_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("h5py")
    f = tmp_path / "demos.json"
    f.write_text('{"simulator": "toy", "task": "toy", "n_demos": 2, "policy": "toy", '
                 '"n_envs": 2}', encoding="utf-8")  # fmt: skip
    out = tmp_path / "d.hdf5"
    assert main(["collect-demos", "--config", str(f), "--out", str(out), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["n_demos"] == 2 and record["path"] == str(out) and out.is_file()
    f.write_text('{"simulator": "toy", "task": "toy", "n_demo": 2}', encoding="utf-8")
    assert main(["collect-demos", "--config", str(f), "--out", str(tmp_path / "e.hdf5")]) == 2
    err = capsys.readouterr().err
    assert "n_demo" in err and "Traceback" not in err
