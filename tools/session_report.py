"""What a finished session leaves beside its MCAP file: the Rerun recording, the automaton's
picture and a short Markdown report of the figures.

:func:`write_session_outputs` is what ``lfd experiment`` calls once its stack is down (and
``lfd demo`` again, to add its replay checks): ``session.rrd`` (:func:`tools.view_cmd.write_rrd`,
the live viewer's drawing over the recording), ``fsa.png`` (the last task automaton of the
session) and ``report.md``, all in the experiment's folder.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from schemas import messages as m

log = logging.getLogger(__name__)

RRD_NAME = "session.rrd"
FSA_FIGURE_NAME = "fsa.png"
REPORT_NAME = "report.md"


def session_files(out_dir: Path, session: str) -> list[Path]:
    """The session's MCAP file and its rotated parts (``<session>.001.mcap`` ...), in order."""
    first = out_dir / f"{session}.mcap"
    parts = sorted(out_dir.glob(f"{session}.[0-9][0-9][0-9].mcap"))
    return ([first] if first.exists() else []) + parts


def plot_fsa(fsa: m.TaskFSA, path: Path) -> Path:
    """The automaton as a picture: one box per node (its skill and frame), arrows with their
    counts, laid out like the viewer's graph (:func:`services.viewer.draw.fsa_layout`)."""
    import cv2

    from services.viewer.draw import fsa_layout

    positions = fsa_layout(fsa, dx=290.0, dy=80.0)
    xs = [p[0] for p in positions.values()] or [0.0]
    ys = [p[1] for p in positions.values()] or [0.0]
    margin, box_w, box_h, title_h = 30, 200, 46, 40
    width = int(max(xs) - min(xs)) + box_w + 2 * margin
    height = int(max(ys) - min(ys)) + box_h + 2 * margin + title_h
    img = np.full((height, width, 3), 255, np.uint8)

    def centre(node_id: str) -> tuple[int, int]:
        x, y = positions[node_id]
        return int(x - min(xs)) + margin + box_w // 2, int(y - min(ys)) + margin + title_h + box_h // 2

    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, f"{fsa.fsa_id} ({fsa.variant})", (margin, 26), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for e in fsa.edges:
        if e.source not in positions or e.target not in positions:
            continue
        (x0, y0), (x1, y1) = centre(e.source), centre(e.target)
        direction = np.array([x1 - x0, y1 - y0], float)
        length = float(np.linalg.norm(direction)) or 1.0
        u = direction / length
        # leave the boxes: clip the arrow at the box borders
        half = np.array([box_w / 2, box_h / 2])
        t = float(min(half / np.maximum(np.abs(u), 1e-9)))
        a = (int(x0 + u[0] * t), int(y0 + u[1] * t))
        b = (int(x1 - u[0] * t), int(y1 - u[1] * t))
        cv2.arrowedLine(img, a, b, (90, 90, 90), 1, cv2.LINE_AA, tipLength=min(0.4, 14 / max(float(np.hypot(b[0] - a[0], b[1] - a[1])), 1.0)))
        mid = ((a[0] + b[0]) // 2 + 4, (a[1] + b[1]) // 2 - 4)
        cv2.putText(img, str(e.count), mid, font, 0.4, (0, 0, 160), 1, cv2.LINE_AA)
    for n in fsa.nodes:
        cx, cy = centre(n.node_id)
        terminal = n.node_id in (fsa.start, fsa.end)
        cv2.rectangle(img, (cx - box_w // 2, cy - box_h // 2), (cx + box_w // 2, cy + box_h // 2),
                      (60, 60, 60) if terminal else (40, 120, 220), 1 if terminal else 2)
        cv2.putText(img, n.node_id, (cx - box_w // 2 + 6, cy - 6), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        if n.skill:
            cv2.putText(img, n.skill[:30], (cx - box_w // 2 + 6, cy + 14), font, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img)
    return path


def _table(header: list[str], rows: list[list[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join("" if v is None else str(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def report_markdown(result: Mapping, out_dir: Path, compares: Mapping[str, int] | None = None) -> str:
    """The report of one experiment result (``result.json``'s content), with the demo's replay
    checks (service -> exit code of ``lfd replay --into SERVICE --compare``) when given."""
    name = result.get("experiment", "experiment")
    parts = [f"# {name}, seed {result.get('seed')}", "", f"Session `{result.get('session')}`, in `{out_dir}`.", ""]
    if result.get("error"):
        parts += [f"**The run stopped early:** {result['error']}", ""]
    files = [
        ("recording (MCAP: `lfd inspect`, `lfd replay`)", result.get("mcap")),
        (f"Rerun view (`{result.get('rerun_command') or 'rerun ' + RRD_NAME}`)", result.get("rrd")),
        ("result (JSON)", str(out_dir / "result.json")),
    ]
    parts += ["## Files", ""] + [f"- {what}: `{Path(p).name}`" for what, p in files if p] + [""]
    demos = result.get("demonstrations") or []
    if demos:
        parts += ["## Demonstrations", "", _table(
            ["#", "configuration", "demonstration", "teacher succeeded", "sim s"],
            [[i + 1, d.get("config"), d.get("demo_id"), "yes" if d.get("success") else "no", d.get("duration_s")] for i, d in enumerate(demos)],
        ), ""]
    if result.get("segmentation"):
        rows = result["segmentation"]
        n_segments = sum(len(d["segments"]) for d in rows)
        framed = sum(1 for d in rows for s in d["segments"] if s.get("frame"))
        labels = sorted({s["label"] for d in rows for s in d["segments"]})
        parts += ["## Segmentation", "",
                  f"{n_segments} segments over {len(rows)} demonstration streams, {len(labels)} skills (labels), "
                  f"{framed} of {n_segments} segments with a frame; joint log probability "
                  f"{result.get('segmentation_log_probability', float('nan')):.1f}.", ""]
        skills = result.get("paper_skills")
        if isinstance(skills, Mapping) and "phases" in skills:
            parts += [f"The paper's skills recognised in {skills.get('recognised')} of {skills.get('phases')} phases.", ""]
        if result.get("figure"):
            parts += [f"![segmentation: one row per demonstration, one coloured bar per segment (the paper's Figure 5)]({Path(result['figure']).name})", ""]
    if result.get("fsa_figure"):
        parts += ["## Task automaton", "", f"The last automaton of the session, `{result.get('fsa_id')}`: one box per skill, arrows with their counts.", "",
                  f"![task automaton]({Path(result['fsa_figure']).name})", ""]
    methods = result.get("methods") or {}
    if methods:
        parts += _methods_section(methods, result.get("trial_results") or [])
    trials = result.get("trial_results") or []
    if trials and not methods:
        parts += ["## Replays in novel configurations", "",
                  f"{result.get('successes')} of {result.get('trials')} succeeded (the simulator's success predicate).", "",
                  _table(["#", "configuration", "success", "detail"],
                         [[i + 1, t.get("config"), "yes" if t.get("success") else "**no**", t.get("reason") or t.get("detail")] for i, t in enumerate(trials)]), ""]
    if compares:
        parts += ["## Deterministic replay", "", _table(
            ["service", "fresh instance fed the recorded inputs"],
            [[s, "identical outputs" if rc == 0 else "**different** (see the demo's output)"] for s, rc in compares.items()],
        ), ""]
    return "\n".join(parts)


def _path_text(path: list[str]) -> str:
    """``a -> b x3 -> end``: a node path with repeats folded."""
    runs: list[list] = []
    for node in path:
        if runs and runs[-1][0] == node:
            runs[-1][1] += 1
        else:
            runs.append([node, 1])
    return " -> ".join(n if k == 1 else f"{n} x{k}" for n, k in runs) or "-"


def _method_trials(name: str, method: Mapping, trial_results: list) -> list:
    """A method's trials: its own list (assembly), else the result's trials run with it (pick-place, peg-in-hole)."""
    return method.get("trial_results") or [t for t in trial_results if t.get("method") == name]


def _methods_section(methods: Mapping, trial_results: list) -> list[str]:
    """The paper's Table 1 analogue and, per failing method, why each trial failed (the recorded
    decisions' evidence that the experiment kept with the trial)."""
    rows = []
    for name, method in methods.items():
        trials = _method_trials(name, method, trial_results)
        reasons: dict[str, int] = {}
        for t in trials:
            if not t.get("success"):
                reasons[t.get("reason", "?")] = reasons.get(t.get("reason", "?"), 0) + 1
        rows.append([name, f"{method.get('successes')} / {len(trials)}",
                     f"{method.get('strict_successes')} / {len(trials)}" if "strict_successes" in method else None,
                     method.get("assists_per_success"), ", ".join(f"{r} x{k}" for r, k in reasons.items()) or "-"])  # fmt: skip
    parts = ["## The methods (the paper's Table 1)", "",
             _table(["method", "succeeded (with assists)", "succeeded without assists", "assists per success", "failures"], rows), ""]
    for name, method in methods.items():
        failed = [t for t in _method_trials(name, method, trial_results) if not t.get("success")]
        if not failed:
            continue
        parts += [f"### Why `{name}` failed", "", _table(
            ["configuration", "family", "reason", "nodes chosen", "the decisions show"],
            [[t.get("config"), t.get("family"), t.get("reason"), f"`{_path_text(t.get('path') or [])}`", t.get("evidence")] for t in failed],
        ), ""]  # fmt: skip
    return parts


def write_report(out_dir: Path, result: Mapping, compares: Mapping[str, int] | None = None) -> Path:
    path = out_dir / REPORT_NAME
    path.write_text(report_markdown(result, out_dir, compares))
    return path


def write_session_outputs(out_dir: Path, result: dict, *, progress: bool = True) -> None:
    """``session.rrd``, ``fsa.png`` and ``report.md`` beside the session's MCAP file; their paths
    go into ``result`` (``rrd``, ``rerun_command``, ``fsa_figure``, ``fsa_id``, ``report``). A part
    that cannot be made is logged and left out (the experiment's result stands without it)."""
    from tools.view_cmd import rerun_command, write_rrd

    files = session_files(out_dir, result.get("session", ""))
    if files:
        try:
            view = write_rrd(files, out_dir / RRD_NAME, progress=progress)
            result["rrd"] = str(view.path)
            result["rerun_command"] = rerun_command(view.path)
            if view.fsa is not None:
                result["fsa_figure"] = str(plot_fsa(view.fsa, out_dir / FSA_FIGURE_NAME))
                result["fsa_id"] = view.fsa.fsa_id
        except Exception as exc:  # the report must not lose the experiment's result
            log.exception("drawing %s failed", out_dir / RRD_NAME)
            print(f"lfd experiment: no {RRD_NAME}: {exc}", file=sys.stderr)
    result["report"] = str(write_report(out_dir, result))
