"""Server-side inline SVG charts for the dashboard: the DbU–DcU scatter (seed Fig. 13, coloured by early-termination
stage as in Fig. 15), the early-termination funnel and the stage-split progress bar.

Pure functions of plain numbers (no DB, no web framework) so they are unit-testable. Scores are unitless in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from html import escape
from typing import Any

# Colours follow the seed's figures where it names them: Fig. 13 marks the chosen DcU+DbU set with red dots;
# Fig. 15 marks grasps dropped after the first (nominal) trial green and after the tenth pink.
COLOR_SELECTED = "#d62728"
COLOR_FULL = "#4c72b0"
COLOR_DROPPED_NOMINAL = "#2ca02c"
COLOR_DROPPED_STAGE2 = "#e377c2"
COLOR_INFEASIBLE = "#7f7f7f"
COLOR_SA_TOP = "#1f4fd6"
COLOR_SAU_TOP = "#1a9850"
STAGE_COLORS = {"nominal": "#8fb8de", "stage2": "#4c72b0", "full": "#1f3d7a"}


@dataclass(frozen=True)
class ScatterPoint:
    """One candidate: ``dbu``/``dcu`` means over its perturbed trials (None when no perturbed trial ran)."""

    index: int
    dbu: float | None
    dcu: float | None
    stopped_early: str | None = None  # None | "nominal" | "stage2" | "infeasible" | "sprt_…" | "beta_…"
    rank: int | None = None  # position in the selected grasp set (1-based), None if not selected
    sa_top: bool = False  # among the top-N by Sa (static, no uncertainty) — Fig. 13's blue circles
    sau_top: bool = False  # among the top-N by SaU — Fig. 13's green squares


def _clamp01(v: float) -> float:
    return 0.0 if v < 0.0 else 1.0 if v > 1.0 else v


def scatter_svg(
    points: list[ScatterPoint], *, width: int = 420, height: int = 380, x_label: str = "DbU", y_label: str = "DcU"
) -> str:
    """DbU (x) against DcU (y) for every candidate, selected members drawn last as red dots with their rank.

    Candidates without perturbed trials (dropped at the nominal trial) are drawn at their value if they have one,
    otherwise at (0, 0), so the count of dots always equals the count of candidates.
    """
    ml, mr, mt, mb = 48, 12, 12, 42
    pw, ph = width - ml - mr, height - mt - mb

    def xy(p: ScatterPoint) -> tuple[float, float]:
        x = _clamp01(p.dbu if p.dbu is not None else 0.0)
        y = _clamp01(p.dcu if p.dcu is not None else 0.0)
        return ml + x * pw, mt + (1.0 - y) * ph

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="chart scatter" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" role="img" aria-label="{escape(x_label)} versus {escape(y_label)} '
        f'of {len(points)} candidates">'
    ]
    out.append(f'<rect x="{ml}" y="{mt}" width="{pw}" height="{ph}" fill="#fff" stroke="#999"/>')
    for i in range(6):
        t = i / 5
        gx, gy = ml + t * pw, mt + (1 - t) * ph
        out.append(f'<line x1="{gx:.1f}" y1="{mt}" x2="{gx:.1f}" y2="{mt + ph}" stroke="#eee"/>')
        out.append(f'<line x1="{ml}" y1="{gy:.1f}" x2="{ml + pw}" y2="{gy:.1f}" stroke="#eee"/>')
        out.append(f'<text x="{gx:.1f}" y="{mt + ph + 14}" font-size="10" text-anchor="middle">{t:.1f}</text>')
        out.append(f'<text x="{ml - 6}" y="{gy + 3:.1f}" font-size="10" text-anchor="end">{t:.1f}</text>')
    out.append(f'<text x="{ml + pw / 2}" y="{height - 8}" font-size="12" text-anchor="middle">{escape(x_label)}</text>')
    out.append(
        f'<text x="12" y="{mt + ph / 2}" font-size="12" text-anchor="middle" '
        f'transform="rotate(-90 12 {mt + ph / 2})">{escape(y_label)}</text>'
    )
    colors = {
        None: COLOR_FULL,
        "nominal": COLOR_DROPPED_NOMINAL,
        "stage2": COLOR_DROPPED_STAGE2,
        "sprt_reject": COLOR_DROPPED_STAGE2,
        "beta_reject": COLOR_DROPPED_STAGE2,
        "infeasible": COLOR_INFEASIBLE,
    }
    for p in sorted((p for p in points if p.rank is None), key=lambda p: p.index):
        x, y = xy(p)
        c = colors.get(p.stopped_early, COLOR_FULL)
        out.append(
            f'<circle class="pt" data-index="{p.index}" cx="{x:.1f}" cy="{y:.1f}" r="2.6" fill="{c}" '
            f'fill-opacity="0.7"><title>#{p.index} {_fmt(p.dbu)} / {_fmt(p.dcu)}'
            f"{' (' + escape(p.stopped_early) + ')' if p.stopped_early else ''}</title></circle>"
        )
    # Fig. 13 compares the chosen set with the top-N of the static methods: Sa blue rings, SaU green squares.
    for p in points:
        x, y = xy(p)
        if p.sau_top:
            out.append(
                f'<rect class="mark sau-top" data-index="{p.index}" x="{x - 5:.1f}" y="{y - 5:.1f}" width="10" '
                f'height="10" fill="none" stroke="{COLOR_SAU_TOP}" stroke-width="1.3"/>'
            )
        if p.sa_top:
            out.append(
                f'<circle class="mark sa-top" data-index="{p.index}" cx="{x:.1f}" cy="{y:.1f}" r="6.5" '
                f'fill="none" stroke="{COLOR_SA_TOP}" stroke-width="1.3"/>'
            )
    for p in sorted((p for p in points if p.rank is not None), key=lambda p: -(p.rank or 0)):
        x, y = xy(p)
        out.append(
            f'<circle class="pt selected" data-index="{p.index}" data-rank="{p.rank}" cx="{x:.1f}" '
            f'cy="{y:.1f}" r="4.2" fill="{COLOR_SELECTED}" stroke="#600" stroke-width="0.8">'
            f"<title>rank {p.rank}: #{p.index} {_fmt(p.dbu)} / {_fmt(p.dcu)}</title></circle>"
        )
    legend = [
        ("full N trials", COLOR_FULL, "dot"),
        ("dropped: nominal", COLOR_DROPPED_NOMINAL, "dot"),
        ("dropped: first 10", COLOR_DROPPED_STAGE2, "dot"),
        ("selected", COLOR_SELECTED, "dot"),
    ]
    if any(p.sa_top for p in points):
        legend.append(("top-N by Sa", COLOR_SA_TOP, "ring"))
    if any(p.sau_top for p in points):
        legend.append(("top-N by SaU", COLOR_SAU_TOP, "square"))
    for i, (name, c, shape) in enumerate(legend):
        lx, ly = ml + 8, mt + 12 + i * 13
        if shape == "dot":
            out.append(f'<circle cx="{lx}" cy="{ly - 3}" r="3.5" fill="{c}"/>')
        elif shape == "ring":
            out.append(f'<circle cx="{lx}" cy="{ly - 3}" r="4" fill="none" stroke="{c}" stroke-width="1.3"/>')
        else:
            out.append(f'<rect x="{lx - 4}" y="{ly - 7}" width="8" height="8" fill="none" stroke="{c}"/>')
        out.append(f'<text x="{lx + 8}" y="{ly}" font-size="10">{name}</text>')
    out.append("</svg>")
    return "".join(out)


@dataclass(frozen=True)
class FunnelStage:
    """One bar of the early-termination funnel: how many candidates entered this stage and the trials it cost."""

    label: str
    candidates: int
    trials: int | None = None


def funnel_svg(stages: list[FunnelStage], *, width: int = 420, bar_height: int = 26, note: str | None = None) -> str:
    """Horizontal bars, widths proportional to the candidates entering each stage (the first stage is 100 %)."""
    gap, ml, top = 8, 8, 8
    height = top + len(stages) * (bar_height + gap) + (18 if note else 0) + 4
    first = max((s.candidates for s in stages), default=0) or 1
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="chart funnel" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" role="img" aria-label="early-termination funnel">'
    ]
    palette = ["#c6dbef", "#8fb8de", "#4c72b0", "#1f3d7a"]
    for i, s in enumerate(stages):
        w = max(2.0, (width - 2 * ml) * s.candidates / first)
        x = ml + ((width - 2 * ml) - w) / 2
        y = top + i * (bar_height + gap)
        fill = palette[min(i, len(palette) - 1)]
        text_fill = "#000" if i < 2 else "#fff"
        label = f"{s.label}: {s.candidates}"
        if s.trials is not None:
            label += f" ({s.trials} trials)"
        out.append(
            f'<g class="stage" data-candidates="{s.candidates}"><rect x="{x:.1f}" y="{y}" width="{w:.1f}" '
            f'height="{bar_height}" fill="{fill}" rx="3"/>'
            f'<text x="{width / 2}" y="{y + bar_height / 2 + 4}" font-size="11" text-anchor="middle" '
            f'fill="{text_fill if w > 200 else "#000"}">{escape(label)}</text></g>'
        )
    if note:
        out.append(f'<text x="{ml}" y="{height - 6}" font-size="11">{escape(note)}</text>')
    out.append("</svg>")
    return "".join(out)


def progress_segments(trials_by_stage: dict[str, int], trials_planned: int) -> list[dict]:
    """Width fractions (0–1) of the progress bar per early-termination stage, in order nominal → first 10 → full N.

    ``trials_planned`` is the job's upper bound (candidates × (1 + N)); trials skipped by early termination count as
    done for the bar only through the caller's choice of ``trials_planned`` — this function does not guess.
    """
    total = max(int(trials_planned), 1)
    segs: list[dict[str, Any]] = []
    for stage, label in (("nominal", "nominal"), ("stage2", "first 10"), ("full", "full N")):
        n = max(int(trials_by_stage.get(stage, 0)), 0)
        segs.append(
            {"stage": stage, "label": label, "trials": n, "fraction": min(n / total, 1.0), "color": STAGE_COLORS[stage]}
        )
    over = sum(s["fraction"] for s in segs) - 1.0
    if over > 0:
        segs[-1]["fraction"] = max(segs[-1]["fraction"] - over, 0.0)
    return segs


def _fmt(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f}"
