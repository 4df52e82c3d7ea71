"""One static HTML page with every table and figure of a run (figures inlined as base64 PNG,
no scripts, no external links: it reads offline)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

from ..atomic import write_text
from .run_dir import RunDir

_CSS = """body{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}
td,th{border:1px solid #bbb;padding:3px 7px;text-align:right}th{background:#eee}
img{max-width:100%;border:1px solid #ddd;margin:.3em 0}h2{border-bottom:2px solid #446}
.warn{background:#fdd;padding:.5em;border:1px solid #c66}code{background:#f4f4f4}
.summary{border:2px solid #446;padding:.2em 1em;margin:1em 0;background:#f7f7fb}
.summary li{margin:.2em 0;list-style:none}.bad{color:#a00;font-weight:bold}.good{color:#264}
.headline{font-size:1.1em}"""


def _md_table_to_html(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.startswith("|")]
    if len(lines) < 2:
        return f"<pre>{html.escape(text)}</pre>"
    out = ["<table>"]
    for i, ln in enumerate(lines):
        if i == 1:
            continue
        cells = [c.strip() for c in ln.strip("|").split("|")]
        tag = "th" if i == 0 else "td"
        row = []
        for c in cells:
            bold = c.startswith("**") and c.endswith("**")
            c = html.escape(c.strip("*"))
            row.append(f"<{tag}>{'<b>' + c + '</b>' if bold else c}</{tag}>")
        out.append("<tr>" + "".join(row) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return (
        f'<figure><img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(path.name)}</figcaption></figure>"
    )


def _section(title: str, parts: list[str]) -> str:
    return f"<h2>{html.escape(title)}</h2>\n" + "\n".join(parts) if parts else ""


def _summary_box(rep: dict[str, Any]) -> str:
    """The headline and every check, failed ones first, each marked."""
    items = []
    for w in sorted(rep.get("warnings", []), key=lambda w: bool(w["ok"])):
        mark = '<span class="good">✓</span>' if w["ok"] else '<span class="bad">✗ WARNING</span>'
        where = f" <code>{html.escape(w['where'])}</code>" if w.get("where") else ""
        items.append(
            f"<li>{mark} [{html.escape(w['code'])}]{where} {html.escape(w['message'])}</li>"
        )
    head = html.escape(rep.get("headline", ""))
    return (
        '<div class="summary"><h2>Summary: what could undermine this result</h2>'
        f'<p class="headline">{head}</p><ul>' + "".join(items) + "</ul></div>"
    )


def _detection(ev: Path) -> list[str]:
    parts = []
    for name, title in (
        ("detection", "Detector metrics: every detector on the ensemble-alone test episodes"),
        ("triggers", "The shield against the random trigger matched to its interventions"),
    ):
        table = ev / "tables" / f"{name}.md"
        if table.exists():
            parts.append(f"<h3>{html.escape(title)}</h3>")
            parts.append(_md_table_to_html(table.read_text(encoding="utf-8")))
    parts.append(
        "<p>Test episodes: the sweep's ensemble-alone episodes (seeds disjoint from the "
        "calibration rollouts); θ and the grid cell were chosen on calibration. Positive = the "
        "episode failed; failure event = the violation, or for a timeout its last step with "
        "task progress; lead time = event - first firing.</p>"
    )
    figs = sorted((ev / "figures").glob("*.png"))
    for prefix in ("roc__", "timing__", "failing__"):
        parts += [_img(p) for p in figs if p.name.startswith(prefix)]
    return parts


def _training(root: Path) -> list[str]:
    """Training curves per checkpoint and, with tensorboard installed, its event files
    (RUN/tensorboard/<checkpoint>/member_XX/)."""
    from importlib.util import find_spec

    from .figures import training_curves_figure
    from .training_logs import write_tensorboard

    parts = []
    all_logs = sorted((root / "checkpoints").glob("*.logs"))
    for logs in all_logs:
        fig = training_curves_figure(logs, root / "figures" / f"training__{logs.stem}.png")
        if fig is not None:
            parts.append(_img(fig))
    if all_logs and find_spec("tensorboard") is not None:
        for logs in all_logs:
            write_tensorboard(logs, root / "tensorboard" / logs.stem)
        parts.append(
            "<p>TensorBoard scalars of every member: <code>tensorboard --logdir "
            f"{html.escape(str(root / 'tensorboard'))}</code></p>"
        )
    elif all_logs:
        parts.append(
            "<p>TensorBoard event files were not written: <code>pip install "
            "'safechem-shield[tensorboard]'</code> adds them.</p>"
        )
    return parts


def _largest_rollouts(root: Path) -> list[Path]:
    """Per (simulator, task) the rollouts file of the largest ensemble size."""
    best: dict[tuple[str, str], tuple[int, Path]] = {}
    for path in (root / "rollouts").glob("*/*/m*.hdf5"):
        size = path.stem[1:]
        key = (path.parent.parent.name, path.parent.name)
        if size.isdigit() and int(size) >= best.get(key, (-1, path))[0]:
            best[key] = (int(size), path)
    return [best[k][1] for k in sorted(best)]


def _video(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return (
        f'<figure><video controls loop muted playsinline src="data:video/mp4;base64,{data}">'
        f"</video><figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def _videos(root: Path) -> list[str]:
    """A few successful and failed rollouts of the largest ensemble per (simulator, task),
    replayed and encoded (RUN/videos/<sim>/<task>/m<k>/<demo>.mp4); `videos.VIDEOS_ENV`
    sets how many of each (0: none)."""
    from ..errors import RenderUnavailable
    from .videos import episode_videos, video_available, videos_per_outcome

    per, files = videos_per_outcome(), _largest_rollouts(root)
    if per == 0 or not files:
        return []
    if not video_available():
        return ["<p>No videos: <code>pip install 'safechem-shield[video]'</code> adds them.</p>"]
    parts = []
    for path in files:
        label = "/".join(path.relative_to(root / "rollouts").with_suffix("").parts)
        try:
            videos = episode_videos(path, root / "videos" / label, per)
        except RenderUnavailable as exc:
            parts.append(f"<p>{html.escape(label)}: no videos ({html.escape(str(exc))}).</p>")
            continue
        for v in videos:
            outcome = "success" if v.success else f"failed ({v.violation_kind or 'no success'})"
            parts.append(_video(v.path, f"{label} {v.demo}: {outcome}, seed {v.seed}, "
                                f"{v.length} steps (ensemble alone, replayed)"))  # fmt: skip
    return parts


def _calibration(root: Path) -> list[str]:
    """Per calibrated (simulator, task, size): the grid, θ and the density figure."""
    parts = []
    for cal in sorted((root / "calibration").glob("*/*/m*")):
        label = "/".join(cal.relative_to(root / "calibration").parts)
        err = cal / "calibration_error.txt"
        if err.exists():
            parts.append(
                f'<h3>{html.escape(label)}</h3><p class="warn">not calibrated: '
                + html.escape(err.read_text(encoding="utf-8"))
                + "</p>"
            )
        if (cal / "grid.md").exists():
            info = json.loads((cal / "calibration.json").read_text(encoding="utf-8"))
            chosen = info.get("settings") or {"window": info["window"], "n_peaks": info["n_peaks"]}
            settings = ", ".join(f"{k}={v}" for k, v in chosen.items()) or "its config as given"
            parts.append(
                f"<h3>{html.escape(label)}: {html.escape(info.get('switcher', 'peak-window'))} "
                f"{html.escape(settings)} (F1 {info['chosen_f1']:.3f} on calibration; "
                f"{info['n_success']} successful / {info['n_failed']} failed "
                "rollouts)</h3>"
            )
            parts.append(_md_table_to_html((cal / "grid.md").read_text(encoding="utf-8")))
        th = cal / "thresholds.json"
        if th.exists():
            t = json.loads(th.read_text(encoding="utf-8"))
            rows = [
                "| q | " + " | ".join(f"θ[{c}]" for c in t["components"]) + " |",
                "|" + "---|" * (len(t["components"]) + 1),
            ]
            rows += [
                f"| {q} | " + " | ".join(f"{v:.3g}" for v in t["theta"][i]) + " |"
                for i, q in enumerate(t["quantiles"])
            ]
            parts.append(_md_table_to_html("\n".join(rows)))
        if (cal / "density.png").exists():
            parts.append(_img(cal / "density.png"))
    return parts


def build_report(run: RunDir) -> Path:
    """Write RUN/report.html from whatever stages the run has finished."""
    root = run.root
    body: list[str] = [f"<h1>SAFE-CHEM run <code>{html.escape(root.name)}</code></h1>"]
    if run.manifest_path.exists():
        man = json.loads(run.manifest_path.read_text(encoding="utf-8"))
        vers = ", ".join(f"{k} {v}" for k, v in man.get("versions", {}).items() if v)
        body.append(
            f"<p>config hash <code>{man.get('config_hash', '')[:16]}</code>; "
            f"{html.escape(vers)}</p>"
        )
    ev = run.evaluation
    if (ev / "report.json").exists():
        rep = json.loads((ev / "report.json").read_text(encoding="utf-8"))
        if rep.get("missing_cells"):
            body.append(
                f'<p class="warn">INCOMPLETE: {len(rep["missing_cells"])} cell(s) have '
                "no result: " + html.escape(", ".join(rep["missing_cells"][:20])) + "</p>"
            )
        if rep.get("uncalibrated"):
            body.append(
                '<p class="warn">not run (no thresholds; n/c in the tables): '
                + html.escape(", ".join(rep["uncalibrated"][:20]))
                + "</p>"
            )
        body.append(_summary_box(rep))
    names = {
        "success": "Task success rate (%) by ensemble size and threshold",
        "violations": "Safety-violation rate (%) by ensemble size and threshold",
        "ensemble_size": "Success rate of the ensemble alone by size",
        "details": "Every row: interventions, switch step, completion time",
    }
    parts = [
        f"<h3>{html.escape(title)}</h3>"
        + _md_table_to_html((ev / "tables" / f"{name}.md").read_text(encoding="utf-8"))
        for name, title in names.items()
        if (ev / "tables" / f"{name}.md").exists()
    ]
    figs = sorted((ev / "figures").glob("*.png"))
    parts += [_img(p) for p in figs if p.name.startswith(("sweep__", "traces__"))]
    body.append(_section("Evaluation", parts))
    body.append(_section("Does the shield know when? (held-out test episodes)", _detection(ev)))
    body.append(_section("Episodes of the ensemble alone (videos)", _videos(root)))
    body.append(_section("Training", _training(root)))
    body.append(_section("Calibration (grid search and thresholds)", _calibration(root)))
    cmp_md = run.compare / "comparison.md"
    if cmp_md.exists():
        body.append(
            _section(
                "Cross-simulator comparison",
                [_md_table_to_html(cmp_md.read_text(encoding="utf-8"))],
            )
        )
    page = (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>SAFE-CHEM run "
        f"{html.escape(root.name)}</title><style>{_CSS}</style></head><body>\n"
        + "\n".join(b for b in body if b)
        + "\n</body></html>\n"
    )
    write_text(run.report, page)
    return run.report
