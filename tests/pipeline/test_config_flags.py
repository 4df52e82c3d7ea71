"""--config (JSON or YAML), dotted --set, --calibrator / --switcher into a PipelineConfig."""

from __future__ import annotations

import argparse

import pytest

from safechem_core.cli.config_flags import add_config_flags, config_from_args
from safechem_core.errors import ConfigError


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_config_flags(p)
    return p.parse_args(list(argv))


def test_yaml_config_then_flags_then_set(tmp_path) -> None:
    f = tmp_path / "run.yaml"
    f.write_text(
        "tasks: [toy]\nswitcher:\n  name: peak-window\n  config: {burn_in: 5}\n"
        "evaluation:\n  n_groups: 4\n",
        encoding="utf-8",
    )
    ns = _parse(
        "--config", str(f), "--groups", "2", "--set", "evaluation.n_groups=3",
        "--set", "switcher.config.burn_in=10", "--set", "calibrator.name=conformal",
    )  # fmt: skip
    cfg = config_from_args(ns)
    assert cfg.evaluation.n_groups == 3  # --set is applied last
    assert cfg.switcher.name == "peak-window" and cfg.switcher.config == {"burn_in": 10}
    assert cfg.calibrator.name == "conformal"


def test_component_flags_and_a_bare_switcher_name(tmp_path) -> None:
    cfg = config_from_args(_parse("--switcher", "progress", "--switcher-config", '{"stall_s": 2}'))
    assert cfg.switcher.name == "progress" and cfg.switcher.config == {"stall_s": 2}
    f = tmp_path / "c.json"
    f.write_text('{"switcher": "any-of"}', encoding="utf-8")
    assert config_from_args(_parse("--config", str(f))).switcher.name == "any-of"


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--set", "evaluation.n_groups"], "KEY=VALUE"),
        (["--tasks", "toy", "--set", "tasks.x=1"], "not a section"),
        (["--set", "evaluation.n_groupz=1"], "n_groupz"),
    ],
)
def test_bad_overrides_name_the_key(argv, match) -> None:
    with pytest.raises(ConfigError, match=match):
        config_from_args(_parse(*argv))


def test_a_yaml_file_that_is_not_a_mapping_is_refused(tmp_path) -> None:
    f = tmp_path / "bad.yml"
    f.write_text("- a\n- b\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not a mapping"):
        config_from_args(_parse("--config", str(f)))
    f.write_text("a: [1, 2\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid YAML"):
        config_from_args(_parse("--config", str(f)))
