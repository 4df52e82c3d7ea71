"""The run directory: its layout, the resolved config, and the manifest of what was used.

Layout::

    RUN/config.json                         the resolved PipelineConfig
    RUN/manifest.json                       versions, config hash, sha256 of every artifact
    RUN/demos/<task>.hdf5, RUN/checkpoints/<task>.pt         (demo on real components)
    RUN/rollouts/<sim>/<task>/m<k>.hdf5     the ensemble alone (robomimic layout + extras)
    RUN/calibration/<sim>/<task>/m<k>/      thresholds.json, grid.{md,csv}, calibration.json,
                                            density.png
    RUN/evaluation/                         cells/*.json, report.json, tables/, figures/
    RUN/compare/                            the cross-simulator comparison
    RUN/report.html                         everything above on one offline page

Everything is written atomically; the manifest is rewritten after each stage.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import sys
from pathlib import Path

from ..atomic import write_json
from ..datasets import file_sha256
from ..errors import ConfigError
from ..schemas import load_model, validate_model
from .config import PipelineConfig, RunManifest, StageRecord, config_hash


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def default_run_dir() -> Path:
    """runs/<UTC timestamp>."""
    return Path("runs") / dt.datetime.now(dt.timezone.utc).strftime("%Y%m%d-%H%M%S")


def versions() -> dict[str, str | None]:
    """Package versions (the `version` command's, plus the pipeline's optional ones)."""
    import importlib.metadata as md

    from ..cli.version_cmd import versions as core_versions

    out = core_versions()
    for name in ("matplotlib", "ray"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    return out


class RunDir:
    """A run directory (see the module docstring)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    # ------------------------------------------------------------------ paths

    @property
    def config_path(self) -> Path:
        return self.root / "config.json"

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    def inside(self, *parts: str) -> Path:
        """`root / parts...`, refusing any path that would leave the run directory.

        Simulator and task names come from configs; a name like ``../../etc`` or an absolute
        path must not make the pipeline write outside the run.
        """
        for part in parts:
            if not part or part in {".", ".."} or "/" in part or "\\" in part or "\0" in part:
                raise ConfigError(
                    f"{part!r} cannot be used as a path component of run directory "
                    f"{self.root}: it would leave the run. Fix: use a plain simulator / task "
                    "name such as 'mujoco' or 'lift'."
                )
        path = self.root.joinpath(*parts)
        root = self.root.resolve()
        if not path.resolve().is_relative_to(root):
            raise ConfigError(
                f"{path} resolves outside the run directory {root} (a symlink?). Fix: keep "
                "the run's folders inside it."
            )
        return path

    def rollouts(self, sim: str, task: str, size: int) -> Path:
        return self.inside("rollouts", sim, task, f"m{int(size)}.hdf5")

    def calibration(self, sim: str, task: str, size: int) -> Path:
        return self.inside("calibration", sim, task, f"m{int(size)}")

    def thresholds(self, sim: str, task: str, size: int) -> Path:
        return self.calibration(sim, task, size) / "thresholds.json"

    @property
    def evaluation(self) -> Path:
        return self.root / "evaluation"

    @property
    def compare(self) -> Path:
        return self.root / "compare"

    @property
    def report(self) -> Path:
        return self.root / "report.html"

    # ------------------------------------------------------------------ config + manifest

    def write_config(self, cfg: PipelineConfig) -> None:
        """Store the resolved config and start (or keep) the manifest."""
        write_json(self.config_path, cfg.model_dump(mode="json"))
        man = self.manifest() if self.manifest_path.exists() else None
        h = config_hash(cfg.model_dump(mode="json"))
        if man is None or man.config_hash != h:
            man = RunManifest(
                created_utc=_now(),
                config_hash=h,
                versions=versions(),
                command=list(sys.argv),
                stages=man.stages if man is not None else {},
            )
        else:
            man = man.model_copy(update={"versions": versions()})
        write_json(self.manifest_path, man.model_dump(mode="json"))

    def config(self) -> PipelineConfig:
        """The run's resolved config."""
        if not self.config_path.exists():
            raise ConfigError(
                f"{self.config_path}: not found; {self.root} is not a run directory. Fix: run "
                "`safechem-shield rollouts --out DIR` (or `demo`) first."
            )
        cfg: PipelineConfig = load_model(PipelineConfig, self.config_path)
        return cfg

    def manifest(self) -> RunManifest:
        m: RunManifest = load_model(RunManifest, self.manifest_path)
        return m

    def record_stage(
        self,
        name: str,
        artifacts: list[Path],
        wall_s: float = 0.0,
        inputs: list[Path] | None = None,
    ) -> None:
        """Add a stage with the sha256 of its artifacts (and inputs) to the manifest."""
        man = (
            self.manifest()
            if self.manifest_path.exists()
            else RunManifest(created_utc=_now(), config_hash="", versions=versions())
        )
        files = {self._rel(p): file_sha256(p) for p in artifacts if p.is_file()}
        stages = dict(man.stages)
        stages[name] = StageRecord(
            name=name, finished_utc=_now(), artifacts=files, wall_s=round(wall_s, 3)
        )
        ins = dict(man.inputs)
        for p in inputs or []:
            if p.is_file():
                ins[str(p)] = file_sha256(p)
        man = man.model_copy(update={"stages": stages, "inputs": ins})
        write_json(
            self.manifest_path,
            validate_model(RunManifest, man.model_dump(mode="json")).model_dump(mode="json"),
        )

    def _rel(self, p: Path) -> str:
        try:
            return str(p.resolve().relative_to(self.root.resolve()))
        except ValueError:
            return str(p)

    def load_json(self, rel: str) -> object:
        return json.loads((self.root / rel).read_text(encoding="utf-8"))
