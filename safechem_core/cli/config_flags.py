"""Command-line flags shared by the pipeline commands, turned into a `PipelineConfig`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..pipeline.config import PipelineConfig
from ..schemas import validate_model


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


def apply_sets(data: dict[str, Any], sets: list[str] | None) -> dict[str, Any]:
    """Dotted ``a.b.c=value`` overrides (value parsed as JSON, else kept as a string)."""
    for item in sets or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(
                f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. "
                "--set evaluation.n_groups=3 or --set switcher.config.burn_in=10"
            )
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw  # a bare string such as a name or a path
        node = data
        parts = key.strip().split(".")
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


def add_component_flags(p: argparse.ArgumentParser) -> None:
    """--config (JSON or YAML), dotted --set, and the calibrator / switcher by name."""
    g = p.add_argument_group("config")
    g.add_argument("--config", default=None, help="JSON or YAML file of PipelineConfig fields")
    g.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a field by its dotted path (repeatable), e.g. evaluation.n_groups=3",
    )
    g.add_argument("--calibrator", default=None, help="registered calibrator, e.g. conformal")
    g.add_argument("--calibrator-config", default=None, help="JSON (or @file)")
    g.add_argument("--switcher", default=None, help="registered switcher, e.g. progress")
    g.add_argument("--switcher-config", default=None, help="JSON (or @file)")


def add_config_flags(p: argparse.ArgumentParser, *, components: bool = True) -> None:
    """Flags that set `PipelineConfig` fields (every count a flag)."""
    add_component_flags(p)
    g = p.add_argument_group("pipeline settings")
    if components:
        g.add_argument("--sims", default=None, help="simulators, comma-separated")
        g.add_argument("--tasks", default=None, help="tasks, comma-separated")
        g.add_argument("--estimator", default=None, help="registered estimator name")
        g.add_argument("--estimator-config", default=None, help="JSON (or @file); {task} fills")
        g.add_argument("--backup", default=None, help="registered backup name")
        g.add_argument("--backup-config", default=None, help="JSON (or @file)")
        g.add_argument("--max-steps", type=int, default=None, help="episode step limit")
        g.add_argument("--rollout-episodes", type=int, default=None, help="rollouts per size")
        g.add_argument("--rollout-seed", type=int, default=None)
    g.add_argument("--sizes", default=None, help="ensemble sizes, e.g. 1,5,10,15")
    g.add_argument("--thresholds", default=None, help="e.g. none,0.9,0.95,0.99")
    g.add_argument("--groups", type=int, default=None, help="seed groups per cell")
    g.add_argument("--episodes", type=int, default=None, help="episodes per group")
    g.add_argument("--eval-seed", type=int, default=None)
    g.add_argument("--n-envs", type=int, default=None, help="envs stepped together")
    g.add_argument("--executor", choices=["local", "ray"], default=None)
    g.add_argument("--address", default=None, help="Ray cluster address")
    g.add_argument("--workers", type=int, default=None, help="local worker processes (0: none)")


def config_from_args(
    args: argparse.Namespace, base: PipelineConfig | None = None
) -> PipelineConfig:
    """`base` (or the defaults / --config file) updated with the flags that were given."""
    data: dict[str, Any] = base.model_dump(mode="json") if base is not None else {}
    if getattr(args, "config", None):
        data.update(read_config_file(args.config))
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
    if get("thresholds"):
        ev["thresholds"] = [v if v == "none" else float(v) for v in _csv(args.thresholds)]
    if ex.get("kind") == "ray" and get("address") and ex.get("workers") is None:
        ex["workers"] = 0
    apply_sets(data, get("set"))
    source = "pipeline settings"
    if getattr(args, "config", None):
        source += f" (--config {args.config} and the command-line flags)"
    elif get("set"):
        source += " (the command-line flags and --set)"
    cfg: PipelineConfig = validate_model(PipelineConfig, data, source=source)
    return cfg
