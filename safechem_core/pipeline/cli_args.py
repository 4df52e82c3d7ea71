"""Command-line flags shared by the pipeline commands, turned into a `PipelineConfig`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..schemas import validate_model
from .config import PipelineConfig


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _ints(text: str, flag: str) -> list[int]:
    try:
        return [int(v) for v in _csv(text)]
    except ValueError:
        raise ConfigError(f"{flag} {text!r}: expected comma-separated integers, e.g. 1,5") from None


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


def add_config_flags(p: argparse.ArgumentParser, *, components: bool = True) -> None:
    """Flags that set `PipelineConfig` fields (every count a flag)."""
    g = p.add_argument_group("pipeline settings")
    g.add_argument("--config", default=None, help="JSON file of PipelineConfig fields")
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
        data.update(_json("@" + args.config, "--config"))
    get = lambda name: getattr(args, name, None)  # noqa: E731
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
    source = "pipeline settings"
    if getattr(args, "config", None):
        source += f" (--config {args.config} and the command-line flags)"
    cfg: PipelineConfig = validate_model(PipelineConfig, data, source=source)
    return cfg


class Bar:
    """A tqdm progress bar when enabled, else silent; callable with an executor outcome."""

    def __init__(self, total: int, desc: str, enabled: bool = True) -> None:
        self._bar = None
        if enabled and total > 0:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, leave=False, dynamic_ncols=True)

    def __call__(self, _outcome: Any = None) -> None:
        if self._bar is not None:
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
