"""Command-line flags shared by the pipeline commands, turned into a `PipelineConfig`."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..logs import LOGGER
from ..pipeline.config import PipelineConfig
from ..pipeline.names import current_names
from ..schemas import validate_model
from .common import add_alias

log = logging.getLogger(f"{LOGGER}.cli")

#: dotted --set paths of renamed fields: old -> new (the old one still works, with a warning)
RENAMED_PATHS = {"evaluation.thresholds": "evaluation.quantiles"}


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _ints(text: str, flag: str) -> list[int]:
    try:
        return [int(v) for v in _csv(text)]
    except ValueError:
        raise ConfigError(f"{flag} {text!r}: expected comma-separated integers, e.g. 1,5") from None


def json_arg(text: str, flag: str) -> Any:
    """JSON text, or ``@file``, parsed; errors name the flag and the fix."""
    return _json(text, flag)


def _json(text: str, flag: str) -> Any:
    where = flag
    if text.startswith("@"):
        path = Path(text[1:])
        where = f"{flag} {path}"
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(
                f"{where}: cannot read the file ({type(exc).__name__}: {exc}). Fix: check the "
                "path, or pass the JSON inline."
            ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{where}: not valid JSON ({exc.msg}, line {exc.lineno} column {exc.colno}): "
            f"{text[:60]!r}. Fix: correct the JSON (is the file truncated?)."
        ) from None


def read_config_file(path: str | Path, flag: str = "--config") -> dict[str, Any]:
    """A JSON or YAML (``.yaml`` / ``.yml``) file of config fields, as a mapping."""
    p = Path(path)
    if p.suffix.lower() not in (".yaml", ".yml"):
        data = _json("@" + str(p), flag)
    else:
        import yaml

        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(
                f"{flag} {p}: cannot read the file ({exc}). Fix: check the path."
            ) from None
        except yaml.YAMLError as exc:
            raise ConfigError(
                f"{flag} {p}: not valid YAML ({exc}). Fix: correct the file."
            ) from None
    if not isinstance(data, dict):
        raise ConfigError(
            f"{flag} {p}: holds a {type(data).__name__}, not a mapping of config fields. Fix: "
            "write the fields at the top level, e.g. 'tasks: [lift]'."
        )
    return data


def apply_sets(
    data: dict[str, Any],
    sets: list[str] | None,
    example: str = "--set evaluation.n_groups=3 or --set switcher.config.burn_in=10",
) -> dict[str, Any]:
    """Dotted ``a.b.c=value`` overrides (value parsed as JSON, else kept as a string);
    `example` is what the error for a malformed one shows."""
    for item in sets or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(
                f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. {example}"
            )
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw  # a bare string such as a name or a path
        key = key.strip()
        if key in RENAMED_PATHS:
            log.warning(
                "--set %s is deprecated; use --set %s (same meaning). It still works for now.",
                key,
                RENAMED_PATHS[key],
            )
            key = RENAMED_PATHS[key]
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(
                    f"--set {item!r}: {part!r} is a {type(child).__name__}, not a section. Fix: "
                    "set the whole value, or a key of a section."
                )
            node = child
        node[parts[-1]] = value
    return data


def _default(path: str) -> str:
    """``(config: a.b, default: v)``: the config field a flag sets, and its default there."""
    node: Any = PipelineConfig().model_dump(mode="json")
    for part in path.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    shown = ",".join(map(str, node)) if isinstance(node, list) else node
    return f"(config: {path}, default: {shown})"


def add_component_flags(p: argparse.ArgumentParser) -> None:
    """--config (JSON or YAML), dotted --set, and the calibrator / switcher by name."""
    g = p.add_argument_group("config")
    g.add_argument(
        "--config",
        default=None,
        help="JSON or YAML file of PipelineConfig fields (spec/schemas/PipelineConfig.json); "
        "the flags and --set override it",
    )
    g.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a field by its dotted path (repeatable; VALUE parsed as JSON when it "
        "can be), e.g. evaluation.n_groups=3",
    )
    _component_flags(g, "calibrator")
    _component_flags(g, "switcher")


def _component_flags(g: Any, kind: str, config_help: str = "JSON (or @file)") -> None:
    """``--<kind>`` (a registered name) and ``--<kind>-config`` (its config)."""
    g.add_argument(f"--{kind}", default=None, help=f"registered {kind} {_default(kind + '.name')}")
    g.add_argument(f"--{kind}-config", default=None, help=config_help)


def add_config_flags(p: argparse.ArgumentParser, *, components: bool = True) -> None:
    """Flags that set `PipelineConfig` fields (every count a flag); each help names its field."""
    add_component_flags(p)
    g = p.add_argument_group("pipeline settings (unset: the run's config.json, else the default)")
    if components:
        g.add_argument(
            "--sims", default=None, help=f"simulators, comma-separated {_default('simulators')}"
        )
        g.add_argument("--tasks", default=None, help=f"tasks, comma-separated {_default('tasks')}")
        _component_flags(g, "estimator", "JSON (or @file); {task} fills")
        _component_flags(g, "backup")
        g.add_argument(
            "--max-steps",
            type=int,
            default=None,
            help="episode step limit (config: max_episode_steps, default: the task's)",
        )
        g.add_argument(
            "--rollout-episodes",
            type=int,
            default=None,
            help=f"rollouts per size {_default('rollouts.n_episodes')}",
        )
        g.add_argument(
            "--rollout-seed",
            type=int,
            default=None,
            help=f"first rollout seed {_default('rollouts.seed')}",
        )
    g.add_argument("--sizes", default=None, help=f"ensemble sizes {_default('evaluation.sizes')}")
    # its own dest: `calibrate`'s --quantiles (the levels to calibrate) reaches config_from_args
    g.add_argument(
        "--quantiles",
        dest="sweep_quantiles",
        metavar="QUANTILES",
        default=None,
        help=f"the sweep's quantiles q (rows at θ_q), or none {_default('evaluation.quantiles')}",
    )
    # renamed: the values are quantile levels, not thresholds (those are the θ they select)
    add_alias(p, "--thresholds", "--quantiles", "sweep_quantiles", help=argparse.SUPPRESS)
    g.add_argument(
        "--groups",
        type=int,
        default=None,
        help=f"seed groups per cell {_default('evaluation.n_groups')}",
    )
    g.add_argument(
        "--episodes",
        type=int,
        default=None,
        help=f"episodes per group {_default('evaluation.episodes_per_group')}",
    )
    g.add_argument(
        "--eval-seed",
        type=int,
        default=None,
        help=f"first evaluation seed {_default('evaluation.seed')}",
    )
    g.add_argument(
        "--n-envs",
        type=int,
        default=None,
        help=f"envs stepped together {_default('evaluation.n_envs')}, also rollouts.n_envs",
    )
    g.add_argument(
        "--executor", choices=["local", "ray"], default=None, help=_default("executor.kind")
    )
    g.add_argument("--address", default=None, help="Ray cluster address (config: executor.address)")
    g.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"local worker processes, 0: none {_default('executor.workers')}",
    )


#: what `evaluate` and `compare` do not change in a run: the fields that made its rollouts and
#: thresholds (a --config or --set that differs is ignored, with a warning naming the field)
FIXED_AFTER_CALIBRATION = (
    "estimator", "size_field", "rollouts", "calibrator", "quantiles", "components", "grid",
    "nominal",
)  # fmt: skip

#: what `calibrate --grid` does not change in a run: the fields that made its rollouts
FIXED_AFTER_ROLLOUTS = ("estimator", "size_field", "rollouts")


def config_from_args(
    args: argparse.Namespace,
    base: PipelineConfig | None = None,
    keep: tuple[str, ...] = (),
) -> PipelineConfig:
    """`base` (or the defaults / --config file) updated with the flags that were given.

    `keep`: top-level fields taken from `base` whatever --config / --set say (the command
    does not use them, so it must not rewrite them in the run's config.json); a differing
    value is validated, then ignored with a warning that names it."""
    data: dict[str, Any] = base.model_dump(mode="json") if base is not None else {}
    if getattr(args, "config", None):
        data.update(current_names(read_config_file(args.config)))
    _apply_component_flags(data, args)
    _apply_count_flags(data, args)
    apply_sets(data, getattr(args, "set", None))
    cfg: PipelineConfig = validate_model(PipelineConfig, data, source=_source_of(args))
    if base is None or not keep:
        return cfg
    return _keep_fixed(cfg, base, keep, args)


def _apply_component_flags(data: dict[str, Any], args: argparse.Namespace) -> None:
    """--sims / --tasks, the components' --<kind> / --<kind>-config pairs and --max-steps."""
    get = lambda name: getattr(args, name, None)  # noqa: E731
    for kind in ("calibrator", "switcher"):
        if get(kind):
            data[kind] = {"name": get(kind), "config": {}}
        text = get(f"{kind}_config")
        if text:
            ref = data.get(kind) or {"name": "kde" if kind == "calibrator" else "peak-window"}
            ref = {"name": ref, "config": {}} if isinstance(ref, str) else dict(ref)
            ref["config"] = _json(str(text), f"--{kind}-config")
            data[kind] = ref
    if get("sims"):
        data["simulators"] = _csv(args.sims)
    if get("tasks"):
        data["tasks"] = _csv(args.tasks)
    if get("estimator"):
        data["estimator"] = {"name": args.estimator, "config": {}}
    if get("estimator_config"):
        data.setdefault("estimator", {"name": "toy-risky"})
        data["estimator"]["config"] = _json(args.estimator_config, "--estimator-config")
    if get("backup"):
        data["backup"] = {"name": args.backup, "config": {}}
    if get("backup_config"):
        data.setdefault("backup", {"name": "toy"})
        data["backup"]["config"] = _json(args.backup_config, "--backup-config")
    if get("max_steps") is not None:
        data["max_episode_steps"] = args.max_steps


def _apply_count_flags(data: dict[str, Any], args: argparse.Namespace) -> None:
    """The counts, seeds, sizes, quantiles and executor flags into their sections."""
    get = lambda name: getattr(args, name, None)  # noqa: E731
    ro = data.setdefault("rollouts", {})
    ev = data.setdefault("evaluation", {})
    ex = data.setdefault("executor", {})
    for flag, section, key in (
        ("rollout_episodes", ro, "n_episodes"),
        ("rollout_seed", ro, "seed"),
        ("groups", ev, "n_groups"),
        ("episodes", ev, "episodes_per_group"),
        ("eval_seed", ev, "seed"),
        ("executor", ex, "kind"),
        ("address", ex, "address"),
        ("workers", ex, "workers"),
    ):
        if get(flag) is not None:
            section[key] = getattr(args, flag)
    if get("n_envs") is not None:
        ro["n_envs"] = ev["n_envs"] = args.n_envs
    if get("sizes"):
        ev["sizes"] = _ints(args.sizes, "--sizes")
    if get("sweep_quantiles"):
        ev["quantiles"] = [v if v == "none" else float(v) for v in _csv(args.sweep_quantiles)]
    if ex.get("kind") == "ray" and get("address") and ex.get("workers") is None:
        ex["workers"] = 0


def _source_of(args: argparse.Namespace) -> str:
    """What the settings came from, for a validation error's first line."""
    source = "pipeline settings"
    if getattr(args, "config", None):
        source += f" (--config {args.config} and the command-line flags)"
    elif getattr(args, "set", None):
        source += " (the command-line flags and --set)"
    return source


def _keep_fixed(
    cfg: PipelineConfig, base: PipelineConfig, keep: tuple[str, ...], args: argparse.Namespace
) -> PipelineConfig:
    """`cfg` with the `keep` fields of `base` (each differing one ignored with a warning)."""
    mine, theirs = cfg.model_dump(mode="json"), base.model_dump(mode="json")
    ignored = [k for k in keep if mine.get(k) != theirs.get(k)]
    for k in ignored:
        log.warning(
            "%s: %s is fixed by the run's earlier stages; the run's value is kept and the "
            "one given is ignored. Fix: start a new run (--out) to change it.",
            getattr(args, "command", "this command"),
            k,
        )
        mine[k] = theirs[k]
    kept: PipelineConfig = PipelineConfig.model_validate(mine)
    return kept
