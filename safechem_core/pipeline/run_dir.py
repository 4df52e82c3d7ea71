"""The run directory: its layout, the resolved config, and the manifest of what was used.

Layout::

    RUN/config.json                         the resolved PipelineConfig
    RUN/plan.json                           what the stages build and where (`Plan.as_dict`)
    RUN/manifest.json                       versions, config hash, sha256 of every artifact
    RUN/demos/<task>.hdf5, RUN/checkpoints/<task>.pt         (demo on real components)
    RUN/rollouts/<sim>/<task>/m<k>.hdf5     the ensemble alone (robomimic layout + extras)
    RUN/calibration/<sim>/<task>/m<k>/      thresholds.json, grid.{md,csv}, calibration.json,
                                            density.png
    RUN/evaluation/                         cells/*.json, report.json, tables/, figures/
    RUN/compare/                            the cross-simulator comparison
    RUN/report.html                         everything above on one offline page

Everything is written atomically; the manifest is rewritten after each stage. A command that
writes a run holds `RunDir.session()`: the run's advisory lock (``RUN/.lock``: two runs into
one directory would interleave their artifacts), checked before any work (not the filesystem
root, not a foreign non-empty directory, writable, no symlink leading out of the run) and the
temporary files of killed writers removed.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from ..atomic import check_writable_dir, clean_stale_temps, write_json, write_text
from ..datasets import file_sha256
from ..errors import ConfigError
from ..schemas import load_model, validate_model
from .config import PipelineConfig, RunManifest, StageRecord, pipeline_hash
from .names import current_names
from .plan import Plan

LOCK_NAME = ".lock"
#: entries whose presence marks a directory as a run (or one being started)
_RUN_ENTRIES = {
    "config.json",
    "manifest.json",
    "plan.json",
    LOCK_NAME,
    "demos",
    "checkpoints",
    "rollouts",
    "calibration",
    "evaluation",
}


def _unlock(fh: IO[Any] | None) -> None:
    if fh is None:
        return
    import fcntl

    with contextlib.suppress(OSError):
        fh.seek(0)
        fh.truncate()
        fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
    fh.close()


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def default_run_dir() -> Path:
    """runs/<UTC timestamp>."""
    return Path("runs") / dt.datetime.now(dt.timezone.utc).strftime("%Y%m%d-%H%M%S")


def versions() -> dict[str, str | None]:
    """Package versions (the `version` command's, plus the pipeline's optional ones)."""
    import importlib.metadata as md

    from ..versions import versions as core_versions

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
        self._plans: dict[str, Plan] = {}  # by config hash

    # ------------------------------------------------------------------ paths

    @property
    def config_path(self) -> Path:
        return self.root / "config.json"

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    @property
    def plan_path(self) -> Path:
        return self.root / "plan.json"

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
        return self.inside("evaluation")

    @property
    def compare(self) -> Path:
        return self.inside("compare")

    @property
    def lock_path(self) -> Path:
        return self.root / LOCK_NAME

    # ------------------------------------------------------------------ session

    @contextlib.contextmanager
    def session(self, *, create: bool = True) -> Iterator[RunDir]:
        """Check the directory, take its lock and clean stale temporary files, for one command.

        Raises:
            ConfigError: the directory is the filesystem root, a foreign non-empty directory,
                not writable, holds a symlink that leads out of it, or another process holds
                the lock (its pid is named).
        """
        self.check(create=create)
        fh = self._lock()
        try:
            clean_stale_temps(self.root, recursive=True)
            yield self
        finally:
            _unlock(fh)

    def check(self, *, create: bool = True) -> None:
        """The checks of `session` that need no lock (also usable on their own)."""
        res = self.root.resolve()
        if res.parent == res:
            raise ConfigError(
                f"run directory {str(self.root)!r} is the filesystem root; a run writes "
                "config.json, rollouts/, evaluation/... into it. Fix: --out runs/NAME."
            )
        if self.root.exists() and not self.root.is_dir():
            raise ConfigError(
                f"run directory {self.root} exists and is not a directory. Fix: choose another "
                "--out."
            )
        if self.root.is_dir() and not self._looks_like_run():
            entries = sorted(os.listdir(self.root))
            raise ConfigError(
                f"run directory {self.root} is not empty and is not a run directory (it holds "
                f"{entries[:5]}{'...' if len(entries) > 5 else ''}, no config.json); writing a "
                "run there would mix it with other files. Fix: choose a new or empty --out."
            )
        if not create and not self.root.is_dir():
            raise ConfigError(f"{self.root}: not found. Fix: check the run directory.")
        check_writable_dir(self.root, option="run directory")
        self._check_links()

    def _looks_like_run(self) -> bool:
        names = set(os.listdir(self.root))
        return not names or bool(names & _RUN_ENTRIES)

    def _check_links(self) -> None:
        root = self.root.resolve()
        for folder, dirs, files in os.walk(self.root):
            for name in [*dirs, *files]:
                p = Path(folder) / name
                if p.is_symlink() and not p.resolve().is_relative_to(root):
                    raise ConfigError(
                        f"{p} is a symlink to {os.readlink(p)}, outside the run directory "
                        f"{root}; the run would read or write there. Fix: replace the link by "
                        "a real directory (or copy the file) inside the run."
                    )

    def _lock(self) -> IO[Any] | None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows: no advisory lock
            return None
        fh = open(self.lock_path, "a+", encoding="utf-8")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            holder = fh.read().strip() or "?"
            fh.close()
            raise ConfigError(
                f"run directory {self.root} is in use by another safechem-shield process (pid "
                f"{holder}); two runs into one directory would interleave their artifacts. "
                "Fix: wait for it to finish, or use another --out."
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        return fh

    @property
    def report(self) -> Path:
        return self.root / "report.html"

    # ------------------------------------------------------------------ config + manifest

    def write_config(self, cfg: PipelineConfig, say: Callable[[str], None] | None = None) -> None:
        """Store the resolved config and start (or keep) the manifest.

        A different ``config.json`` already in the run is never replaced silently: it is kept
        as ``config.previous.json`` and `say` (when given) tells the user.
        """
        new = cfg.model_dump(mode="json")
        if self.config_path.exists():
            try:
                # a config.json written before a rename is the same settings under old names
                old = current_names(json.loads(self.config_path.read_text(encoding="utf-8")))
            except (OSError, ValueError):
                old = None
            if old != new:
                keep = self.root / "config.previous.json"
                write_text(keep, self.config_path.read_text(encoding="utf-8", errors="replace"))
                if say is not None:
                    say(
                        f"{self.config_path} differs from this run's settings: it is replaced; "
                        f"the previous one is kept as {keep}"
                    )
        write_json(self.config_path, new)
        plan = self.plan(cfg)
        write_json(self.plan_path, plan.as_dict())
        h = plan.config_hash
        man = self.manifest() if self.manifest_path.exists() else None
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

    def plan(self, cfg: PipelineConfig) -> Plan:
        """The plan of `cfg` for this run, resolved once and then kept for as long as this
        object lives (one command), by the config's hash: a changed config is planned again.
        `write_config` records the plan of the config it stores as ``plan.json``."""
        h = pipeline_hash(cfg)
        if h not in self._plans:
            self._plans[h] = Plan.from_config(cfg, self)
        return self._plans[h]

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
        inputs: list[Path] | Mapping[str, str] | None = None,
    ) -> None:
        """Add a stage with the sha256 of its artifacts (and inputs) to the manifest.

        `inputs`: files to hash, or their sha256 by path already (a plan's `inputs`)."""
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
        if isinstance(inputs, Mapping):
            ins.update(inputs)
        else:
            ins.update({str(p): file_sha256(p) for p in inputs or [] if p.is_file()})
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
