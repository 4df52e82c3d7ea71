"""Security rules that must hold for the whole code base (checked on the source, by AST)."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted(p for d in ("safechem_core", "plugins") for p in (ROOT / d).rglob("*.py"))


def _calls(tree: ast.AST) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)]


@functools.cache
def _source_calls() -> list[tuple[Path, list[ast.Call]]]:
    """Every source file with its calls, parsed once for all the rules below."""
    return [(path, _calls(ast.parse(path.read_text(), str(path)))) for path in SOURCES]


def _name(func: ast.expr) -> str:
    if isinstance(func, ast.Name):
        return func.id
    if isinstance(func, ast.Attribute):
        return f"{_name(func.value)}.{func.attr}"
    return "?"


def test_no_eval_exec_or_pickle_loading() -> None:
    banned = {
        "eval",
        "exec",
        "pickle.load",
        "pickle.loads",
        "marshal.loads",
        "yaml.load",
        "numpy.load",
        "np.load",
    }
    found = []
    for path, calls in _source_calls():
        for call in calls:
            name = _name(call.func)
            if name in {"np.load", "numpy.load"}:
                # numpy.load may only be used with allow_pickle=False (its default) spelled out
                ok = any(
                    k.arg == "allow_pickle"
                    and isinstance(k.value, ast.Constant)
                    and k.value.value is False
                    for k in call.keywords
                )
                if ok:
                    continue
            if name in banned:
                found.append(f"{path.relative_to(ROOT)}:{call.lineno}: {name}")
    assert not found, "unsafe deserialisation / code execution:\n" + "\n".join(found)


def test_torch_load_is_always_weights_only() -> None:
    found = []
    for path, calls in _source_calls():
        for call in calls:
            if _name(call.func).endswith("torch.load"):
                ok = any(
                    k.arg == "weights_only"
                    and isinstance(k.value, ast.Constant)
                    and k.value.value is True
                    for k in call.keywords
                )
                if not ok:
                    found.append(f"{path.relative_to(ROOT)}:{call.lineno}")
    assert not found, "torch.load without weights_only=True:\n" + "\n".join(found)


def test_no_shell_subprocesses() -> None:
    found = []
    for path, calls in _source_calls():
        for call in calls:
            if any(
                k.arg == "shell" and isinstance(k.value, ast.Constant) and k.value.value
                for k in call.keywords
            ):
                found.append(f"{path.relative_to(ROOT)}:{call.lineno}")
    assert not found, "subprocess with shell=True:\n" + "\n".join(found)


def test_run_directory_refuses_paths_that_leave_it(tmp_path: Path) -> None:
    import pytest

    from safechem_core.errors import ConfigError
    from safechem_core.pipeline.run_dir import RunDir

    run = RunDir(tmp_path / "run")
    assert (
        run.rollouts("mujoco", "lift", 5)
        == tmp_path / "run" / "rollouts" / "mujoco" / "lift" / "m5.hdf5"
    )
    for bad in ("..", "../../etc", "/etc", "a/b", ""):
        with pytest.raises(ConfigError, match="would leave the run"):
            run.rollouts("mujoco", bad, 5)
        with pytest.raises(ConfigError, match="would leave the run"):
            run.thresholds(bad, "lift", 5)
    (tmp_path / "run" / "rollouts").mkdir(parents=True)
    (tmp_path / "run" / "rollouts" / "evil").symlink_to(tmp_path)
    with pytest.raises(ConfigError, match="resolves outside the run directory"):
        run.rollouts("evil", "lift", 5)
